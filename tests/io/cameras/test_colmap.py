"""COLMAP models: the real cameras.bin, every supported camera model in .bin and .txt, bad models."""

import numpy as np
import pytest
from colmap_files import write_model

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.colmap import read_colmap, read_colmap_intrinsics

Q90Z = (np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4))  # 90 degrees about z (w, x, y, z)


def test_real_colmap_cameras_bin(real_data):
    intrinsics = read_colmap_intrinsics(real_data / "snowmiku_colmap_cameras.bin")
    assert len(intrinsics) == 1
    camera = intrinsics[1]
    assert camera.model == "SIMPLE_RADIAL" and (camera.width, camera.height) == (4032, 3024)
    assert camera.params[:3] == pytest.approx((3276.92, 2016, 1512), abs=0.01)
    assert camera.params[3] == pytest.approx(0.0321, abs=1e-4)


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
