import json

import numpy as np
import pytest
from colmap_files import write_model

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.cameras_json import read_cameras_json
from pairgs_ros.io.cameras.colmap import read_colmap, read_colmap_intrinsics

Q90Z = (np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4))  # 90 degrees about z (w, x, y, z)


def test_real_cameras_json(real_data):
    cameras = read_cameras_json(real_data / "snowmiku_cameras.json")
    assert len(cameras) == 97
    assert {(c.width, c.height) for c in cameras} == {(3958, 2968)}
    assert cameras[0].cx == 3958 / 2 and cameras[0].cy == 2968 / 2
    entry = json.loads((real_data / "snowmiku_cameras.json").read_text())[0]
    np.testing.assert_allclose(cameras[0].center, entry["position"], atol=1e-9)
    np.testing.assert_allclose(cameras[0].rotation.T, entry["rotation"], atol=1e-9)


def test_real_colmap_cameras_bin(real_data):
    intrinsics = read_colmap_intrinsics(real_data / "snowmiku_colmap_cameras.bin")
    assert len(intrinsics) == 1
    camera = intrinsics[1]
    assert camera.model == "SIMPLE_RADIAL" and (camera.width, camera.height) == (4032, 3024)
    assert camera.params[:3] == pytest.approx((3276.92, 2016, 1512), abs=0.01)
    assert camera.params[3] == pytest.approx(0.0321, abs=1e-4)


def _json_cameras(tmp_path, **overrides):
    entry = {"id": 0, "img_name": "frame_0", "width": 64, "height": 48, "position": [0, 0, -2],
             "rotation": np.eye(3).tolist(), "fx": 50.0, "fy": 50.0}
    entry.update(overrides)
    path = tmp_path / "cameras.json"
    path.write_text(json.dumps([entry]))
    return path


def test_cameras_json_pose_convention(tmp_path):
    (camera,) = read_cameras_json(_json_cameras(tmp_path))
    # A camera at z = -2 looking along +z sees the origin 2 units in front of it.
    np.testing.assert_allclose(camera.world_to_camera @ [0, 0, 0, 1], [0, 0, 2, 1])


@pytest.mark.parametrize("overrides, message", [
    ({"fx": 0.0}, "fx must be > 0"),
    ({"rotation": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}, "not orthonormal"),
    ({"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "not orthonormal"),
    ({"position": [0, float("nan"), 0]}, "NaN"),
    ({"width": 0}, "width must be a positive integer"),
])
def test_bad_cameras_json(tmp_path, overrides, message):
    path = _json_cameras(tmp_path, **overrides)
    with pytest.raises(PairGSError, match=message) as info:
        read_cameras_json(path)
    assert str(info.value).startswith(str(path))


def test_cameras_json_missing_field(tmp_path):
    path = tmp_path / "cameras.json"
    path.write_text(json.dumps([{"img_name": "a", "width": 4, "height": 4}]))
    with pytest.raises(PairGSError, match="missing field 'rotation'"):
        read_cameras_json(path)


@pytest.mark.parametrize("binary", [True, False])
def test_colmap_models(tmp_path, binary):
    cameras = [(1, "PINHOLE", 640, 480, (500.0, 510.0, 320.0, 240.0)),
               (2, "SIMPLE_PINHOLE", 320, 240, (250.0, 160.0, 120.0)),
               (3, "OPENCV", 640, 480, (500.0, 500.0, 321.0, 239.0, 0.1, 0.01, 0.0, 0.0)),
               (4, "SIMPLE_RADIAL", 640, 480, (500.0, 320.0, 240.0, 0.0))]
    images = [(i + 1, Q90Z, (1.0, 2.0, 3.0), cam_id, f"img_{cam_id}.jpg") for i, cam_id in enumerate([3, 1, 2, 4])]
    write_model(tmp_path / "sparse" / "0", cameras, images, binary=binary)
    with pytest.warns(UserWarning, match="distortion"):
        result = read_colmap(tmp_path / "sparse" / "0")
    assert [c.name for c in result] == ["img_1.jpg", "img_2.jpg", "img_3.jpg", "img_4.jpg"]
    pinhole, simple, opencv, radial = result
    assert (pinhole.fx, pinhole.fy, pinhole.cx, pinhole.cy) == (500, 510, 320, 240)
    assert (simple.fx, simple.fy, simple.width) == (250, 250, 320)
    assert opencv.model == "OPENCV" and opencv.distortion == (0.1, 0.01, 0.0, 0.0)
    assert radial.distortion == (0.0,)
    np.testing.assert_allclose(pinhole.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(pinhole.translation, [1, 2, 3])


def test_colmap_missing_file(tmp_path):
    write_model(tmp_path / "m", [(1, "PINHOLE", 4, 4, (1.0, 1.0, 2.0, 2.0))], [(1, Q90Z, (0, 0, 0), 1, "a.png")])
    (tmp_path / "m" / "images.bin").unlink()
    with pytest.raises(PairGSError, match="missing images.bin / images.txt"):
        read_colmap(tmp_path / "m")


def test_colmap_truncated_and_unknown_camera(tmp_path):
    write_model(tmp_path / "m", [(1, "PINHOLE", 4, 4, (1.0, 1.0, 2.0, 2.0))], [(1, Q90Z, (0, 0, 0), 7, "a.png")])
    with pytest.raises(PairGSError, match="unknown camera id 7"):
        read_colmap(tmp_path / "m")
    data = (tmp_path / "m" / "cameras.bin").read_bytes()
    (tmp_path / "m" / "cameras.bin").write_bytes(data[:-4])
    with pytest.raises(PairGSError, match="truncated"):
        read_colmap(tmp_path / "m")
