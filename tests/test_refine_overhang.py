"""Stage SR on Gaussians that overhang their masks, as a trained capture's do.

A small generated scene is perturbed towards the shape statistics of trained captures
(docs/formats.md; the ranges below are those of four public captures) without refitting: every
Gaussian is grown in place by a random factor, so sizes spread as in a capture and large ones
spill over object silhouettes, and opacities are redrawn with a capture's near-transparent share.
The nodes are the ground-truth objects themselves, so what is measured is the view check alone.
"""

import dataclasses

import numpy as np
import pytest
from scipy.special import logit
from scipy.stats import norm

from pairgs_ros.cluster_tree import ClusterTree
from pairgs_ros.io.scene import GaussianScene
from pairgs_ros.io.shape import shape_statistics
from pairgs_ros.params import PairGSParams
from pairgs_ros.pipeline import lift
from pairgs_ros.refine import refine

#: targets inside the captures' ranges: median max scale / 8th-NN distance (1.2 – 1.5), spread
#: q90 − q10 of log(max scale / extent) (1.7 – 2.9), opacity median (0.17 – 0.65) and share < 0.1
#: (0.12 – 0.35)
SIZE_PER_KNN8, LOG_SIZE_SPREAD, OPACITY_MEDIAN, LOW_OPACITY_SHARE = 1.35, 2.0, 0.35, 0.2


def overhanging(scene: GaussianScene, seed: int = 0) -> GaussianScene:
    """``scene`` with its Gaussians grown and their opacities redrawn towards a trained capture's."""
    rng = np.random.default_rng(seed)
    # each Gaussian grown by a log-normal factor that widens the size spread to LOG_SIZE_SPREAD
    present = np.ptp(np.quantile(scene.log_scales.max(axis=1), [0.1, 0.9]))
    sigma = np.sqrt(max(LOG_SIZE_SPREAD ** 2 - present ** 2, 0.0)) / (norm.ppf(0.9) - norm.ppf(0.1))
    grown = scene.log_scales + rng.normal(0.0, sigma, len(scene))[:, None].astype(np.float32)
    shape = shape_statistics(GaussianScene(scene.means, scene.quats, grown, scene.opacity_logits, scene.sh))
    grown += np.float32(np.log(SIZE_PER_KNN8 / shape["max_scale_per_knn8"]["q10_q50_q90"][1]))
    # logits normal, with the median and the share below opacity 0.1 of the targets
    mu = logit(OPACITY_MEDIAN)
    logits = rng.normal(mu, (mu - logit(0.1)) / norm.ppf(1 - LOW_OPACITY_SHARE), len(scene)).astype(np.float32)
    return GaussianScene(scene.means, scene.quats, grown, logits, scene.sh)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory, minilm):
    """A small generated scene (its inputs, and its ground-truth objects as tree nodes), as
    generated and perturbed by :func:`overhanging`."""
    from pairgs_ros.eval.benchmark import load_benchmark
    from pairgs_ros.synthetic.options import SynthOptions
    from pairgs_ros.synthetic.tabletop import generate

    path = tmp_path_factory.mktemp("overhang") / "scene"
    generate(path, seed=3, options=SynthOptions(n_gaussians=30000, train_views=16, eval_views=1, width=192,
                                                height=144), encoder=minilm)
    scene = load_benchmark(path)
    objects = [np.nonzero((scene.object == entity["id"]) & ~scene.noise)[0]
               for entity in scene.entities if entity["parent"] < 0]
    tree = ClusterTree(len(scene.object), parent=[-1] * len(objects), level=[1] * len(objects),
                       threshold=[0.6] * len(objects), member_start=np.cumsum([0] + [len(m) for m in objects]),
                       member_index=np.concatenate(objects))
    generated = scene.inputs
    worlds = {"generated": generated, "overhanging": dataclasses.replace(generated, scene=overhanging(generated.scene))}
    return {world: (inputs, lift(inputs, PairGSParams(), device="cpu", progress=False).stats)
            for world, inputs in worlds.items()}, tree


def _objects_with_a_feature(world, tree, view_check):
    inputs, stats = world
    return refine(tree, stats.m_iv, stats.weight, stats.id_maps, [lv.mask_ids for lv in inputs.levels],
                  lambda v: inputs.levels[v].features, inputs.scene.opacities, tau=PairGSParams().tau_iou,
                  view_check=view_check, progress=False).valid.sum()


def test_the_perturbed_scene_has_a_captures_statistics(scenes):
    shape = shape_statistics(scenes[0]["overhanging"][0].scene)
    assert 1.2 <= shape["max_scale_per_knn8"]["q10_q50_q90"][1] <= 1.5
    assert 1.7 <= shape["log_max_scale_per_extent"]["spread"] <= 2.9
    assert 0.17 <= shape["opacity"]["q10_q50_q90"][1] <= 0.65 and 0.12 <= shape["opacity"]["below_0.1"] <= 0.35


def test_most_objects_keep_a_feature_with_the_default_view_check(scenes):
    worlds, tree = scenes
    default = PairGSParams().view_check
    for name, world in worlds.items():
        kept = _objects_with_a_feature(world, tree, default)
        assert kept >= 0.8 * len(tree), f"{name}: {kept} of {len(tree)} objects keep a feature"
    # the paper's pixel check loses most of them once Gaussians overhang
    assert _objects_with_a_feature(worlds["overhanging"], tree, "id-map") < 0.5 * len(tree)
