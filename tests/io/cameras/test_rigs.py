"""Synthetic rigs: a camera looking at a point, and rings of cameras around a target."""

import numpy as np
import pytest

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.camera import Camera
from pairgs_ros.io.cameras.rigs import look_at, orbit_cameras


def _pixel(camera, point):
    x = camera.world_to_camera[:3, :3] @ point + camera.world_to_camera[:3, 3]
    return np.array([camera.fx * x[0] / x[2] + camera.cx, camera.fy * x[1] / x[2] + camera.cy]), x[2]


@pytest.mark.parametrize("eye", [(3.0, -1.0, 2.0), (0.0, 0.0, 5.0)])  # the second looks straight down
def test_look_at_sees_the_target_at_the_centre_with_up_above(eye):
    target = np.array([0.5, 0.2, 0.1])
    camera = Camera(look_at(eye, target), 100, 100, 50, 40, 100, 80)
    pixel, depth = _pixel(camera, target)
    assert depth > 0 and np.allclose(pixel, [50, 40])
    np.testing.assert_allclose(camera.center, eye, atol=1e-12)
    if eye[0]:  # image up is the scene's +z where it is defined
        assert _pixel(camera, target + [0, 0, 0.1])[0][1] < 40


def test_orbit_cameras_share_the_count_by_ring_and_look_at_the_target():
    target = np.array([0.0, 0.0, 0.5])
    cameras = orbit_cameras(target, 2.0, (10.0, 60.0), 9, 64, 48, fov_x_deg=90.0, prefix="o")
    assert len(cameras) == 9 and cameras[0].name == "o_0000" and cameras[-1].name == "o_0008"
    heights = np.array([c.center[2] for c in cameras]) - target[2]
    low = np.isclose(heights, 2.0 * np.sin(np.radians(10.0)))
    assert low.sum() == 6 and np.isclose(heights[~low], 2.0 * np.sin(np.radians(60.0))).all()  # by circumference
    assert cameras[0].fx == pytest.approx(32.0)  # 90° across 64 pixels
    for camera in cameras:
        pixel, depth = _pixel(camera, target)
        assert np.linalg.norm(camera.center - target) == pytest.approx(2.0)
        assert depth > 0 and np.allclose(pixel, [32, 24])
    with pytest.raises(PairGSError, match="count >= 1"):
        orbit_cameras(target, 1.0, (), 3, 8, 8)


@pytest.mark.parametrize("up", [(0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (0.6, 0.0, 0.8)])
def test_orbit_cameras_about_another_up_vector(up):
    target, up = np.array([0.0, 0.0, 0.5]), np.array(up)
    upright = orbit_cameras(target, 2.0, (30.0,), 4, 64, 48)
    for camera, reference in zip(orbit_cameras(target, 2.0, (30.0,), 4, 64, 48, up=up), upright):
        assert (camera.center - target) @ up == pytest.approx(2.0 * np.sin(np.radians(30.0)))
        assert np.allclose(_pixel(camera, target)[0], [32, 24])
        assert _pixel(camera, target + 0.1 * up)[0][1] < 24  # image up is ``up``
    assert np.array_equal(orbit_cameras(target, 2.0, (30.0,), 4, 64, 48, up=(0.0, 0.0, 1.0))[1].world_to_camera,
                          upright[1].world_to_camera)
