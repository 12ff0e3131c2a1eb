import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pairgs_ros.errors import PairGSError
from pairgs_ros.target import (
    TargetOptions,
    inliers,
    make_target,
    oriented_normals,
    principal_pose,
    split_selection,
    uniform_subsample,
    voxel_representatives,
)


def test_split_selection():
    split = split_selection(np.array([1, 3]), 5, keep=np.array([True, True, True, False, True]))
    assert split.target.tolist() == [1] and split.background.tolist() == [0, 2, 4]


def _cloud(n=400, seed=0):
    return np.random.default_rng(seed).uniform(0, 1, (n, 3))


def test_defaults_drop_only_unseen_gaussians():
    points = _cloud()
    seen = np.ones(len(points))
    seen[[5, 7]] = 0
    split = make_target(np.arange(100), points, np.full(len(points), 0.5), TargetOptions(), seen)
    assert split.dropped == {"unseen": 2} and len(split.target) == 98 and 5 not in split.target
    assert len(split.background) == 300  # the background is every unselected Gaussian
    kept = make_target(np.arange(100), points, np.full(len(points), 0.5), TargetOptions(target_drop_unseen=False), seen)
    assert len(kept.target) == 100 and kept.dropped == {}


def test_opacity_options():
    points = _cloud()
    opacities = np.linspace(0, 1, len(points))
    split = make_target(np.arange(200), points, opacities, TargetOptions(min_opacity=0.1, target_min_opacity=0.3))
    assert (opacities[split.target] >= 0.3).all() and (opacities[split.background] >= 0.1).all()
    assert split.dropped["opacity"] == int(((opacities[:200] >= 0.1) & (opacities[:200] < 0.3)).sum())


def test_outlier_removal_drops_far_points_only():
    rng = np.random.default_rng(1)
    blob = rng.normal(0, 0.01, (500, 3))
    far = np.array([[1.0, 0, 0], [0, -1.0, 0.5]])
    keep = inliers(np.concatenate([blob, far]), k=8, std_ratio=2.0)
    assert not keep[-2:].any() and keep[:-2].mean() > 0.97
    assert inliers(blob[:5], k=8, std_ratio=2.0).all()  # too few points to judge


def test_voxel_keeps_one_gaussian_per_voxel_nearest_its_mean():
    points = np.array([[0.01, 0.01, 0.01], [0.04, 0.04, 0.04], [0.02, 0.02, 0.02], [0.55, 0.0, 0.0]])
    keep = voxel_representatives(points, 0.1)
    assert keep.tolist() == [False, False, True, True]  # the mean of the first voxel is 0.0233
    dense = _cloud(5000)
    kept = dense[voxel_representatives(dense, 0.25)]
    assert len(kept) == 64 and len(np.unique(np.floor(kept / 0.25), axis=0)) == 64
    assert voxel_representatives(np.zeros((0, 3)), 0.1).shape == (0,)


def test_max_points_is_uniform_and_deterministic():
    first, again = uniform_subsample(1000, 100), uniform_subsample(1000, 100)
    assert first.sum() == 100 and (first == again).all()
    assert 30 < first[:500].sum() < 70  # spread over the whole range, not a prefix
    points = _cloud(1000)
    split = make_target(np.arange(1000), points, np.ones(1000), TargetOptions(target_max_points=100))
    assert len(split.target) == 100 and split.dropped == {"max_points": 900}


def test_bad_options_are_one_line_errors():
    with pytest.raises(PairGSError, match=r"target_voxel=-1.0: expected a number >= 0"):
        TargetOptions(target_voxel=-1.0)
    with pytest.raises(PairGSError, match=r"target_outlier_k=2.5: expected an integer"):
        TargetOptions(target_outlier_k=2.5)
    with pytest.raises(PairGSError, match=r"target_outlier_std=0.0"):
        TargetOptions(target_outlier_std=0.0)


def test_normals_are_shortest_axes_facing_the_views():
    rng = np.random.default_rng(2)
    n = 50
    rotations = Rotation.random(n, random_state=3)
    quats = rotations.as_quat()[:, [3, 0, 1, 2]]  # (w, x, y, z)
    log_scales = np.log(np.column_stack([np.full(n, 0.05), np.full(n, 0.002), np.full(n, 0.03)]))  # y shortest
    means = rng.normal(size=(n, 3))
    axis = rotations.as_matrix()[:, :, 1]
    # Views on the side the axis points to for the first half, on the other side for the rest.
    side = np.where(np.arange(n) < n // 2, 1.0, -1.0)[:, None]
    view_centres = means + 3 * side * axis
    seen = np.ones(n)
    seen[-1] = 0
    normals = oriented_normals(quats, log_scales, means, view_centres, seen)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", normals, axis)), 1, atol=1e-6)
    facing = np.einsum("ij,ij->i", normals, view_centres - means)
    assert (facing[:-1] > 0).all()
    # Unseen (its views' side would flip it): the stored quaternion's axis, sign and all.
    np.testing.assert_allclose(normals[-1], axis[-1], atol=1e-6)


def test_principal_pose_of_a_rotated_box():
    rng = np.random.default_rng(4)
    local = rng.uniform(-1, 1, (3000, 3)) * [0.2, 0.05, 0.01]
    truth = Rotation.from_euler("zyx", [40, 10, -25], degrees=True)
    points = truth.apply(local) + [1.0, 2.0, 3.0]
    pose = principal_pose(points)
    np.testing.assert_allclose(pose.centroid, points.mean(axis=0))
    assert np.linalg.det(pose.axes) == pytest.approx(1.0)
    np.testing.assert_allclose(np.abs(pose.axes.T @ truth.as_matrix()), np.eye(3), atol=0.02)
    np.testing.assert_allclose(Rotation.from_quat(pose.quaternion).as_matrix(), pose.axes, atol=1e-9)
    np.testing.assert_allclose(pose.box_size, [0.4, 0.1, 0.02], rtol=0.03)
    np.testing.assert_allclose(pose.box_centre, [1.0, 2.0, 3.0], atol=0.01)
    for column in pose.axes[:, :2].T:  # the sign convention: largest component positive
        assert column[np.argmax(np.abs(column))] > 0
    assert principal_pose(np.zeros((0, 3))) is None
    single = principal_pose(np.array([[1.0, 2.0, 3.0]]))
    np.testing.assert_allclose(single.centroid, [1, 2, 3])
    np.testing.assert_allclose(single.box_size, 1e-3)
