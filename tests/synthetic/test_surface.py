import numpy as np
from scipy.spatial.transform import Rotation

from pairgs_ros.synthetic.surface import normal_frames
from pairgs_ros.synthetic.toy import TOY_OBJECTS, make_toy_scene


def test_normal_frames_put_z_on_the_normal():
    normals = np.random.default_rng(0).normal(size=(100, 3))
    normals[0] = [1, 0, 0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    quats = normal_frames(normals)
    z_axis = Rotation.from_quat(quats[:, [1, 2, 3, 0]]).apply([0, 0, 1])
    np.testing.assert_allclose(z_axis, normals, atol=1e-9)


def test_toy_scene_is_deterministic_and_labelled():
    a, b = make_toy_scene(n_gaussians=2000, n_views=6, seed=3), make_toy_scene(n_gaussians=2000, n_views=6, seed=3)
    assert len(a.scene) == 2000 and a.labels.shape == (2000,)
    np.testing.assert_array_equal(a.scene.means, b.scene.means)
    assert sorted(set(a.labels.tolist())) == list(range(len(TOY_OBJECTS)))
    assert len(a.cameras) == 6
    ball = a.scene.means[a.labels == 1]
    np.testing.assert_allclose(np.linalg.norm(ball - TOY_OBJECTS[1][3], axis=1), 0.06, atol=1e-3)
    # Gaussians are flat: the normal axis is the smallest.
    assert (a.scene.scales[:, 2] < a.scene.scales[:, :2].min(axis=1)).all()
