"""The Camera type: scaling, its centre, and the fields it refuses."""

import numpy as np
import pytest

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.camera import Camera


def _camera(**overrides):
    args = dict(world_to_camera=np.eye(4), fx=100.0, fy=120.0, cx=32.0, cy=24.0, width=64, height=48,
                name="cam")
    args.update(overrides)
    return Camera(**args)


def test_camera_scaled_and_center():
    w2c = np.eye(4)
    w2c[:3, 3] = [1, 2, 3]
    camera = _camera(world_to_camera=w2c).scaled(32, 12)
    assert (camera.width, camera.height) == (32, 12)
    assert camera.fx == 50 and camera.fy == 30 and camera.cx == 16 and camera.cy == 6
    np.testing.assert_allclose(camera.center, [-1, -2, -3])


@pytest.mark.parametrize("overrides, message", [
    ({"fx": 0.0}, "fx must be > 0"),
    ({"fy": -3.0}, "fy must be > 0"),
    ({"width": 0}, "width must be a positive integer"),
    ({"height": 0}, "height must be a positive integer"),
    ({"world_to_camera": np.full((4, 4), np.nan)}, "NaN"),
    ({"world_to_camera": np.diag([2.0, 1, 1, 1])}, "orthonormal"),
])
def test_bad_camera(overrides, message):
    with pytest.raises(PairGSError, match=message):
        _camera(**overrides)
