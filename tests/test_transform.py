import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pairgs_ros.errors import PairGSError
from pairgs_ros.transform import Sim3


def test_identity_by_default():
    points = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(Sim3().apply(points), points, atol=1e-6)


def test_scale_rotation_translation_in_that_order():
    # 90 degrees about z: x -> y. p' = s R p + t.
    sim3 = Sim3(2.0, Rotation.from_euler("z", 90, degrees=True).as_quat(), [1.0, 0.0, -1.0])
    out = sim3.apply([[1.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    np.testing.assert_allclose(out, [[1.0, 2.0, -1.0], [1.0, 0.0, 5.0]], atol=1e-6)
    assert out.dtype == np.float32


def test_quaternion_is_normalised_and_xyzw():
    sim3 = Sim3(rotation=[0.0, 0.0, 2.0, 0.0])  # 180 degrees about z, not unit
    assert sim3.rotation == (0.0, 0.0, 1.0, 0.0)
    np.testing.assert_allclose(sim3.apply([[1.0, 2.0, 3.0]]), [[-1.0, -2.0, 3.0]], atol=1e-6)
    np.testing.assert_allclose(sim3.matrix, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)


def test_round_trip_with_the_inverse():
    rng = np.random.default_rng(1)
    quat = Rotation.random(random_state=2).as_quat()
    sim3 = Sim3(0.37, quat, rng.normal(size=3))
    points = rng.normal(size=(20, 3))
    back = (np.asarray(sim3.apply(points), np.float64) - sim3.translation) @ np.linalg.inv(sim3.matrix).T
    np.testing.assert_allclose(back, points, atol=1e-5)


@pytest.mark.parametrize("kwargs, message", [
    ({"scale": 0.0}, "scene_scale"), ({"scale": float("nan")}, "scene_scale"), ({"scale": "big"}, "scene_scale"),
    ({"rotation": [0, 0, 0, 0]}, "non-zero quaternion"), ({"rotation": [0, 0, 1]}, "quaternion"),
    ({"translation": [0, 0, float("inf")]}, "3 finite numbers"), ({"translation": [1, 2]}, "3 finite numbers"),
])
def test_bad_values(kwargs, message):
    with pytest.raises(PairGSError, match=message):
        Sim3(**kwargs)
