"""3DGS cameras.json: the real sample, the pose convention, bad entries."""

import json

import numpy as np
import pytest

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.cameras_json import read_cameras_json


def test_real_cameras_json(real_data):
    cameras = read_cameras_json(real_data / "snowmiku_cameras.json")
    assert len(cameras) == 97
    assert {(c.width, c.height) for c in cameras} == {(3958, 2968)}
    assert cameras[0].cx == 3958 / 2 and cameras[0].cy == 2968 / 2
    entry = json.loads((real_data / "snowmiku_cameras.json").read_text())[0]
    np.testing.assert_allclose(cameras[0].center, entry["position"], atol=1e-9)
    np.testing.assert_allclose(cameras[0].rotation.T, entry["rotation"], atol=1e-9)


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
