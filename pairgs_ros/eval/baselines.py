"""The two baselines of ``pairgs eval``, from the same inputs as PairGS.

``lang-per-gaussian`` (Dr.Splat / Occam's LGS style): mask features lifted to every Gaussian in
their full dimension, per-Gaussian cosine with the query, the threshold chosen by a sweep on the
scene's own 3D IoU — a generous, ground-truth-tuned threshold, reported. ``point-cluster`` (a
weak geometric reference): k-means on centres and colours, cluster features by averaging, the
same selection and rejection rules as PairGS. Both share one lifting per scene
(:func:`per_gaussian_features`), and both publish their selections through the answer path's
default target options, as PairGS does.
"""

from __future__ import annotations

import time
from typing import Tuple

import numpy as np

from ..params import PairGSParams
from .benchmark import BenchmarkScene, Selections, answer_queries

BASELINES = ("lang-per-gaussian", "point-cluster")


def per_gaussian_features(scene: BenchmarkScene) -> Tuple[np.ndarray, np.ndarray, float]:
    """(N, D) float32 mask features lifted to every Gaussian in their full dimension (the
    PairGS-full lifting without any PCA), L2-normalised, zeros where no mask was seen; (N,)
    each Gaussian's total contribution to the training views (what drops unseen targets); seconds."""
    from ..raster import ViewInput, gather_views, prepare

    started = time.perf_counter()
    views = [ViewInput(camera, level.mask_ids, level.features)
             for camera, level in zip(scene.inputs.cameras, scene.inputs.levels)]
    stats = gather_views(prepare(scene.inputs.scene, "cpu"), views, lift="full", keep_id_maps=False, progress=False)
    features = stats.lifted
    features /= np.maximum(np.linalg.norm(features, axis=1, keepdims=True), 1e-12)
    features[stats.lifted_weight <= 0] = 0.0
    return features, stats.weight.sum(axis=1, dtype=np.float64).astype(np.float32), time.perf_counter() - started


def lang_per_gaussian(scene: BenchmarkScene, encoder, features, seen, seconds) -> Selections:
    from ..target import make_target

    gaussians = scene.inputs.scene
    texts = encoder.encode([q["text"] for q in scene.queries])
    cosines = features @ texts.T  # (N, Q)
    thresholds = np.round(np.linspace(0.2, 0.9, 15), 3)
    present = [q for q, query in enumerate(scene.queries) if query["targets"]]
    truths = {q: scene.truth(scene.queries[q]) for q in present}
    mean_iou = []
    for threshold in thresholds:  # the sweep: the best threshold on the 3D IoU of present queries
        ious = []
        for q in present:
            chosen = cosines[:, q] >= threshold
            union = (truths[q] | (chosen & ~scene.noise)).sum()
            ious.append((truths[q] & chosen).sum() / union if union else 0.0)
        mean_iou.append(np.mean(ious))
    best = float(thresholds[int(np.argmax(mean_iou))])
    indices = [np.nonzero(cosines[:, q] >= best)[0] for q in range(len(scene.queries))]
    records = [{"rejected": len(index) == 0} for index in indices]
    targets = [make_target(index, gaussians.means, gaussians.opacities, seen_weight=seen).target for index in indices]
    return Selections(indices, targets, seconds, features.shape[1], records, {"threshold": best})


def point_cluster(scene: BenchmarkScene, encoder, features, seen, seconds, clusters: int = 128,
                  seed: int = 0) -> Selections:
    from sklearn.cluster import MiniBatchKMeans

    from ..cache import SegmentationModel
    from ..cluster_tree import ClusterTree

    started = time.perf_counter()
    gaussians = scene.inputs.scene
    extent = np.ptp(gaussians.means, axis=0).max() or 1.0
    points = np.hstack([gaussians.means / extent, 0.3 * gaussians.colors])
    labels = MiniBatchKMeans(n_clusters=clusters, random_state=seed, n_init=3, batch_size=4096).fit_predict(points)
    sums = np.zeros((clusters, features.shape[1]))
    np.add.at(sums, labels, features)
    norms = np.linalg.norm(sums, axis=1, keepdims=True)
    counts = np.bincount(labels, minlength=clusters)
    # The clusters as a flat tree (all roots), so that queries go through the same selection.
    flat = ClusterTree(len(labels), parent=np.full(clusters, -1), level=np.ones(clusters, np.int64),
                       threshold=np.zeros(clusters), member_start=np.concatenate([[0], np.cumsum(counts)]),
                       member_index=np.argsort(labels, kind="stable"))
    features_c = np.where(norms > 0, sums / np.maximum(norms, 1e-12), 0.0).astype(np.float32)
    # Queries read the tree, its features and the seen weight (the target options); no normal is asked for.
    model = SegmentationModel(tree=flat, node_features=features_c, node_valid=norms[:, 0] > 0, encoder=encoder.name,
                              params=PairGSParams(), gaussian_weight=seen,
                              view_centres=np.zeros((len(labels), 3), np.float32))
    indices, targets, records = answer_queries(scene, model, encoder, scores_for_oracle=False)
    return Selections(indices, targets, seconds + time.perf_counter() - started, features.shape[1], records,
                      {"clusters": clusters})
