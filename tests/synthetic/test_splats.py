"""Emulation v2's Gaussians against the shape statistics of trained captures."""

import numpy as np
import pytest

from pairgs_ros.io.cameras.cameras_json import read_cameras_json
from pairgs_ros.io.scene import read_ply
from pairgs_ros.io.shape import shape_statistics, unseen
from pairgs_ros.synthetic.options import SynthOptions
from pairgs_ros.synthetic.splats import SHRINK, Candidates, detail, fit_to_surface, thin
from pairgs_ros.synthetic.tabletop import generate

# 20,000 Gaussians and 8 views: every statistic within 0.07 of a 200,000-Gaussian, 100-view scene's
# (measured on seeds 0-5 before the silhouette fit: log-size spread 1.92-1.98 against 1.92-1.93, kNN spread 1.64-1.68
# against 1.67-1.68, largest scale per kNN distance 1.32-1.34 against 1.31, the others equal), at
# the full views' size: the silhouette fit tolerates an overhang of a few training pixels, so
# smaller images leave more of it (64 x 48: 0.17 of the largest Gaussians reach past the surface)
SMALL_V2 = SynthOptions.from_json("v2", n_gaussians=20000, train_views=8, eval_views=1)


@pytest.fixture(scope="module")
def v2_scene(tmp_path_factory, minilm):
    folder = tmp_path_factory.mktemp("v2") / "scene"
    generate(folder, seed=11, options=SMALL_V2, encoder=minilm)
    gt = np.load(folder / "gt" / "gaussians.npz")
    return read_ply(folder / "point_cloud" / "iteration_0" / "point_cloud.ply"), gt, \
        read_cameras_json(folder / "cameras.json")


def test_v2_statistics_lie_in_the_captures_range(v2_scene, outside_captures):
    # (the captures themselves lie in it: tests/io/test_shape.py)
    scene, _, cameras = v2_scene
    assert len(scene) == 20000
    assert unseen(scene.means, cameras) == 0  # no Gaussian where no camera looked, the room's neither
    assert outside_captures(shape_statistics(scene)) == {}


def test_v2_labels(v2_scene):
    scene, gt, _ = v2_scene
    entity, noise = gt["entity"], gt["noise"]
    # straddling Gaussians carry the entity they were spawned on and are the only boundary noise
    assert 0 < noise.mean() <= 0.031 and (entity[noise] >= 0).all()
    # the room and the floaters: background, about 6 % of the Gaussians, the largest ones
    background = entity < 0
    assert 0.055 <= background.mean() <= 0.065 and not noise[background].any()
    largest = np.exp(scene.log_scales.max(axis=1))
    assert np.median(largest[background]) > 4 * np.median(largest[~background])
    # the transparent population holds surface Gaussians of objects too, not only background
    assert (scene.opacities[entity > 0] < 0.1).mean() > 0.1


def test_sizes_follow_detail(v2_scene):
    scene, gt, _ = v2_scene
    largest = np.exp(scene.log_scales.max(axis=1))
    table, objects = gt["entity"] == 0, gt["entity"] > 0
    # the flat, uniform table gets fewer, larger Gaussians than the objects on it
    assert np.median(largest[table]) > 1.25 * np.median(largest[objects])  # measured: 1.39


def test_detail_marks_edges_and_texture():
    rng = np.random.default_rng(0)
    # a flat square in z = 0, its left half plain and its right half of random colours, with a
    # vertical face along its far edge
    flat = rng.uniform(0, 0.1, (4000, 2))
    points = np.vstack([np.column_stack([flat, np.zeros(4000)]),
                        np.column_stack([rng.uniform(0, 0.1, 1000), np.full(1000, 0.1), rng.uniform(0, 0.02, 1000)])])
    normals = np.vstack([np.tile([0.0, 0, 1], (4000, 1)), np.tile([0.0, 1, 0], (1000, 1))])
    colors = np.full((5000, 3), 0.5)
    textured = np.nonzero(points[:4000, 0] > 0.06)[0]
    colors[textured] = rng.uniform(0, 1, (len(textured), 3))
    score = detail(Candidates(points, normals, colors, np.zeros(5000, np.int32)), rng)
    plain = (points[:4000, 0] < 0.04) & (points[:4000, 1] < 0.08)
    edge = (points[:4000, 1] > 0.098) & (points[:4000, 0] < 0.04)
    assert score[:4000][plain].max() == 0 and score[:4000][edge].mean() > 0.5 and score[textured].mean() > 0.9


def test_thin_keeps_density_proportional_to_the_weight():
    rng = np.random.default_rng(1)
    weight = np.where(np.arange(100000) < 50000, 1.0, 4.0)
    kept = thin(weight, 10000, rng)
    assert len(kept) == 10000 and len(np.unique(kept)) == 10000
    assert 3.6 < (kept >= 50000).sum() / (kept < 50000).sum() < 4.4


def test_the_silhouette_fit_shrinks_what_reaches_past_the_surface():
    # a 1 m square of surface centres at 1 cm, and Gaussians 4 cm long along x (reach 8 cm):
    # 2.5 cm in from the edge x = 1, inside, and at the edge with pixels that hide the overhang
    axis = np.arange(101) * 0.01
    surface = np.stack(np.meshgrid(axis, axis, [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    points = np.array([[0.975, 0.5, 0], [0.5, 0.5, 0], [0.975, 0.2, 0]])
    scales = np.tile([0.04, 0.01, 0.02], (3, 1))
    fitted = fit_to_surface(surface, points, np.tile([1.0, 0, 0, 0], (3, 1)), scales, np.array([0.001, 0.001, 0.1]),
                            tolerance=2)
    # its tip lies 5.5 cm past the edge column (over half the reach): shrunk to 3 cm, still 3.5 cm
    # past of 6, then to 2.25 cm, 2 cm past of 4.5: within the surface
    assert fitted[0, :2] == pytest.approx([0.04 * SHRINK ** 2, 0.01])
    # a shrunk one's normal axis stays at most its shorter in-plane one
    assert fitted[0, 2] == pytest.approx(0.01)
    # inside, or past by less than two pixels: as they were
    np.testing.assert_array_equal(fitted[1:], scales[1:])
