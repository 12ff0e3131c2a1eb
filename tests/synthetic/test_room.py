import numpy as np

from pairgs_ros.io.cameras.rigs import orbit_cameras
from pairgs_ros.synthetic.room import ROOM_HALF, TABLE_HEIGHT, floater_centres, room_meshes


def test_the_room_encloses_the_table_and_the_cameras():
    meshes = room_meshes()
    assert len(meshes) == 5
    low = np.min([mesh.bounds[0] for mesh, _ in meshes], axis=0)
    high = np.max([mesh.bounds[1] for mesh, _ in meshes], axis=0)
    assert np.allclose(low[:2], -ROOM_HALF - 0.02) and np.allclose(high[:2], ROOM_HALF + 0.02)
    assert np.isclose(low[2], -TABLE_HEIGHT - 0.02) and high[2] > 1.0  # above every orbit camera


def test_floaters_lie_in_front_of_the_cameras():
    cameras = orbit_cameras((0, 0, 0.05), 1.0, (25, 45), 12, 64, 48, fov_x_deg=55)
    points = floater_centres(cameras, 500, np.random.default_rng(0), near=0.1, far=0.5)
    assert points.shape == (500, 3)
    # each lies within near..far of some camera and projects inside that camera's image
    inside = np.zeros(500, bool)
    for camera in cameras:
        local = points @ camera.rotation.T + camera.translation
        u = camera.fx * local[:, 0] / local[:, 2] + camera.cx
        v = camera.fy * local[:, 1] / local[:, 2] + camera.cy
        inside |= (local[:, 2] > 0.099) & (np.linalg.norm(local, axis=1) < 0.5 * np.hypot(1, 0.7)) \
            & (u >= 0) & (u < 64) & (v >= 0) & (v < 48)
    assert inside.all()
    assert floater_centres(cameras, 0, np.random.default_rng(0)).shape == (0, 3)
