import numpy as np
import pytest

from pairgs_ros.io.cameras.camera import Camera
from pairgs_ros.io.cameras.rigs import look_at
from pairgs_ros.io.scene import GaussianScene
from pairgs_ros.raster import ViewInput, gather_views, prepare, view_stats
from pairgs_ros.raster import multiview
from pairgs_ros.raster.stats import composite
from pairgs_ros.raster.visibility import centre_visibility
from pairgs_ros.synthetic.toy import make_toy_scene


def _camera(width=80, height=60):
    # Looks along +y from y = −3 at the origin: camera depth grows with y.
    return Camera(look_at((0, -3, 0), (0, 0, 0)), 80.0, 80.0, width / 2, height / 2, width, height, "cam")


def _layers():
    """A wall of opaque Gaussians at y = 0, a second wall 0.5 behind it, and a Gaussian beside
    the walls (nothing in front of it)."""
    xs, zs = np.meshgrid(np.linspace(-0.5, 0.5, 11), np.linspace(-0.4, 0.4, 9))
    wall = np.column_stack([xs.ravel(), np.zeros(xs.size), zs.ravel()])
    means = np.concatenate([wall, wall + [0.0, 0.5, 0.0], [[1.2, 0.5, 0.0]]])
    n = len(means)
    scales = np.tile([0.08, 0.01, 0.08], (n, 1))
    return GaussianScene.from_arrays(means, np.tile([1.0, 0, 0, 0], (n, 1)), scales, np.full(n, 0.9),
                                     np.full((n, 3), 0.5)), wall.shape[0]


def test_centres_behind_an_opaque_wall_are_hidden():
    scene, k = _layers()
    seen = centre_visibility(prepare(scene, "cpu"), _camera(), (40, 30))
    assert (seen.weight[:k] > 0).all()
    assert (seen.weight[k:2 * k] == 0).all()
    assert seen.weight[-1] > 0
    assert seen.id_map.shape == (30, 40)
    assert set(np.unique(seen.id_map)) - {-1} <= set(range(k)) | {len(scene) - 1}
    # Without the front wall the back one is seen.
    back = centre_visibility(prepare(scene.subset(np.arange(k, len(scene))), "cpu"), _camera(), (40, 30))
    assert (back.weight > 0).all()


def test_weight_is_the_footprint_mass():
    # One Gaussian alone: the compositing's Σ_p α_p (T = 1 everywhere) is its footprint mass.
    scene = GaussianScene.from_arrays([[0.0, 0.0, 0.0]], [[1.0, 0, 0, 0]], [[0.05, 0.01, 0.03]], [0.7],
                                      [[0.5, 0.5, 0.5]])
    prepared = prepare(scene, "cpu")
    seen = centre_visibility(prepared, _camera(), (40, 30))
    composited = view_stats(prepared, _camera()).weight
    np.testing.assert_allclose(seen.weight, composited, rtol=0.02)
    assert seen.center_px[0] == 30 * 80 + 40


def _toy_views(toy, prepared):
    views = []
    for camera in toy.cameras:
        ids = view_stats(prepared, camera).id_map
        views.append(ViewInput(camera, np.where(ids >= 0, toy.labels[np.maximum(ids, 0)], -1),
                               np.eye(len(toy.names), dtype=np.float32)))
    return views


def test_fast_lift_tests_centres_without_compositing(monkeypatch):
    # PairGS-Fast's statistics from the depth test: ID maps at the buffer's size, a fraction of
    # the full compositing's work, the centre's mask as its index and lifted labels as good.
    monkeypatch.setattr(multiview, "FAST_MIN_SIZE", (160, 120))
    toy = make_toy_scene(n_gaussians=8000, n_views=3, width=320, height=240, seed=2)
    prepared = prepare(toy.scene, "cpu")
    views = _toy_views(toy, prepared)
    fast = gather_views(prepared, views, lift="fast", progress=False)
    full = gather_views(prepared, views, lift="full", progress=False)
    assert all(ids.shape == (120, 160) for ids in fast.id_maps)
    assert fast.evaluations < full.evaluations / 2
    visible = fast.m_iv != multiview.INVISIBLE
    np.testing.assert_array_equal(fast.m_max[visible], fast.m_center[visible])
    np.testing.assert_array_equal(fast.m_iv[visible], np.where(fast.m_center >= 0, fast.m_center, -1)[visible])
    assert (full.m_iv[visible] != multiview.INVISIBLE).mean() > 0.97
    both = visible & (full.m_iv >= 0)
    assert (fast.m_iv[both] == full.m_iv[both]).mean() > 0.95
    seen = fast.lifted_weight > 0
    assert seen.mean() > 0.9 and (fast.lifted[seen].argmax(axis=1) == toy.labels[seen]).mean() > 0.95


@pytest.mark.parametrize("lift", [None, "full"])
def test_composited_statistics_are_the_compositing(lift):
    # Every variant but Fast keeps the compositing's weights and mask indices bit for bit.
    toy = make_toy_scene(n_gaussians=3000, n_views=2, width=64, height=48, seed=4)
    prepared = prepare(toy.scene, "cpu")
    views = _toy_views(toy, prepared)
    stats = gather_views(prepared, views, lift=lift, progress=False)
    for v, view in enumerate(views):
        out = composite(prepared, view.camera, mask_ids=view.mask_ids if lift else None,
                        mask_features=view.features if lift else None)
        np.testing.assert_array_equal(stats.weight[:, v], out.weight)
        np.testing.assert_array_equal(stats.id_maps[v], out.id_map)
        expected = view_stats(prepared, view.camera, mask_ids=view.mask_ids)
        np.testing.assert_array_equal(stats.m_iv[:, v], expected.m_iv)
        np.testing.assert_array_equal(stats.m_max[:, v], expected.m_max)



def test_a_faint_wall_hides_nothing_and_centres_off_the_view_weigh_nothing():
    scene, k = _layers()
    faint = GaussianScene.from_arrays(scene.means, scene.quats, np.exp(scene.log_scales),
                                      np.r_[np.full(k, 0.3), np.full(len(scene) - k, 0.9)],
                                      np.full((len(scene), 3), 0.5))
    seen = centre_visibility(prepare(faint, "cpu"), _camera(), (40, 30))
    assert (seen.weight > 0).all()  # the front wall (opacity 0.3 < 1/2) has no core
    behind = GaussianScene.from_arrays([[0.0, -4.0, 0.0], [3.0, 0.0, 0.0]], [[1.0, 0, 0, 0]] * 2, [[0.05] * 3] * 2,
                                       [0.9, 0.9], [[0.5] * 3] * 2)
    off = centre_visibility(prepare(behind, "cpu"), _camera(), (40, 30))
    assert (off.weight == 0).all() and (off.center_px == -1).all()


def test_the_depth_test_does_not_depend_on_the_thread_count():
    import numba

    toy = make_toy_scene(n_gaussians=6000, n_views=1, width=96, height=72, seed=3)
    prepared = prepare(toy.scene, "cpu")
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = centre_visibility(prepared, toy.cameras[0], (48, 36))
    finally:
        numba.set_num_threads(before)
    many = centre_visibility(prepared, toy.cameras[0], (48, 36))
    np.testing.assert_array_equal(one.weight, many.weight)
    np.testing.assert_array_equal(one.id_map, many.id_map)
