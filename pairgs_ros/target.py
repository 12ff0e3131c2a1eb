"""From a query's selection to the clouds a robot receives: a grasp-ready target and the background.

Kept apart from the node (no ROS here) so that ``pairgs query`` and the node publish the same
points. The steps, each an option of :class:`TargetOptions`:

0. ``target_complete`` (on by default; applied by the answer path, which holds the model): the
   selection is completed first (:mod:`pairgs_ros.completion`: the Gaussians the tree left out
   that belong with it, less its members that are no surface: near-transparent or oversized);
1. ``min_opacity`` keeps only Gaussians at least this opaque, in the target and the background;
2. ``target_min_opacity`` drops faint Gaussians from the target alone;
3. ``target_drop_unseen`` (on by default) drops target Gaussians no training view saw: they
   contributed nothing to any image, so nothing supports their position, and a grasp planner
   would treat them as surface;
4. ``target_outlier_k`` > 0 removes statistical outliers: points whose mean distance to their k
   nearest target neighbours exceeds the mean of that distance by ``target_outlier_std``
   standard deviations (PCL's StatisticalOutlierRemoval rule);
5. ``target_voxel`` > 0 keeps one Gaussian per voxel of that edge (the one nearest its voxel's
   mean), in the output frame's units (metres of ``frame_id`` on the node);
6. ``target_max_points`` > 0 keeps at most that many, a uniform subsample with a fixed seed.

Everything but steps 0 and 3 is off by default: outlier removal can cut thin parts (a handle), and
the voxel size and point budget are the consumer's to choose. Each step works on indices, so
colours and normals follow the points. Normals are each Gaussian's shortest axis, flipped
towards the cameras that saw it; the pose is the target's centroid with its principal axes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

from .io.scene import quat_matrices
from .params import BOOLEAN, Interval, check_values

#: The target options and their constraints (the node declares its parameters from these).
TARGET_CONSTRAINTS = {
    "target_complete": BOOLEAN,
    "min_opacity": Interval("float", 0, 1),
    "target_min_opacity": Interval("float", 0, 1),
    "target_drop_unseen": BOOLEAN,
    "target_outlier_k": Interval("int", 0),
    "target_outlier_std": Interval("float", 0, closed="neither"),
    "target_voxel": Interval("float", 0),
    "target_max_points": Interval("int", 0),
}
#: Seed of the ``target_max_points`` subsample: the same target gives the same points.
SUBSAMPLE_SEED = 0


@dataclass(frozen=True)
class TargetOptions:
    """How a selection becomes the published target (see the module docstring); validated."""

    target_complete: bool = True
    min_opacity: float = 0.0
    target_min_opacity: float = 0.0
    target_drop_unseen: bool = True
    target_outlier_k: int = 0
    target_outlier_std: float = 2.0
    target_voxel: float = 0.0
    target_max_points: int = 0

    def __post_init__(self):
        for name, value in check_values(dataclasses.asdict(self), TARGET_CONSTRAINTS).items():
            object.__setattr__(self, name, value)


#: One line per option, for the node's parameter descriptions and the CLI's help.
TARGET_DESCRIPTIONS = {
    "target_complete": "complete the selection with the Gaussians the tree left out that belong with it",
    "min_opacity": "publish only Gaussians at least this opaque (target and background)",
    "target_min_opacity": "drop target Gaussians less opaque than this",
    "target_drop_unseen": "drop target Gaussians that no training view saw",
    "target_outlier_k": "statistical outlier removal on the target: neighbours k (0: off)",
    "target_outlier_std": "statistical outlier removal: drop beyond mean + this many standard deviations",
    "target_voxel": "voxel down-sampling of the target, voxel edge in frame_id units (0: off)",
    "target_max_points": "at most this many target points, a deterministic uniform subsample (0: no limit)",
}


@dataclass(frozen=True)
class TargetSplit:
    """Indices of the Gaussians published as target and as background.

    Attributes
    ----------
    target : (K,) int64, sorted
        Selected Gaussians that pass every target option.
    background : (B,) int64, sorted
        Every unselected Gaussian that passes ``min_opacity``.
    dropped : dict
        How many selected Gaussians each target step removed (``opacity``, ``unseen``,
        ``outliers``, ``voxel``, ``max_points``).
    """

    target: np.ndarray
    background: np.ndarray
    dropped: Dict[str, int] = field(default_factory=dict)


def split_selection(selected: np.ndarray, n: int, keep: Optional[np.ndarray] = None) -> TargetSplit:
    """Target and background of ``n`` Gaussians for the selected indices ``selected`` (K,);
    ``keep`` (n,) bool restricts both (e.g. ``opacity >= min_opacity``)."""
    mask = np.zeros(n, bool)
    mask[np.asarray(selected, np.int64)] = True
    keep = np.ones(n, bool) if keep is None else np.asarray(keep, bool)
    return TargetSplit(target=np.flatnonzero(mask & keep), background=np.flatnonzero(~mask & keep))


def make_target(selected: np.ndarray, points: np.ndarray, opacities: np.ndarray,
                options: TargetOptions = TargetOptions(), seen_weight: Optional[np.ndarray] = None) -> TargetSplit:
    """The published target and background of a selection.

    Parameters
    ----------
    selected : (K,) int indices of the selected Gaussians
    points : (N, 3) the Gaussians' centres in the output frame (voxels and outlier distances
        are measured there)
    opacities : (N,) in [0, 1]
    options : TargetOptions
    seen_weight : (N,) each Gaussian's total contribution to the training views; needed by
        ``target_drop_unseen`` (skipped when None)
    """
    keep = opacities >= options.min_opacity if options.min_opacity > 0 else None
    split = split_selection(selected, len(points), keep)
    target, dropped = split.target, {}

    def apply(name: str, mask: np.ndarray) -> None:
        nonlocal target
        dropped[name] = int(len(target) - mask.sum())
        target = target[mask]

    if options.target_min_opacity > 0:
        apply("opacity", opacities[target] >= options.target_min_opacity)
    if options.target_drop_unseen and seen_weight is not None:
        apply("unseen", seen_weight[target] > 0)
    if options.target_outlier_k > 0:
        apply("outliers", inliers(points[target], options.target_outlier_k, options.target_outlier_std))
    if options.target_voxel > 0:
        apply("voxel", voxel_representatives(points[target], options.target_voxel))
    if 0 < options.target_max_points < len(target):
        apply("max_points", uniform_subsample(len(target), options.target_max_points))
    return TargetSplit(target=target, background=split.background, dropped=dropped)


def inliers(points: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    """(K,) bool: not a statistical outlier among ``points`` (K, 3) (see the module docstring).
    With k or fewer points every point is kept."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, np.float64)
    if len(points) <= k:
        return np.ones(len(points), bool)
    distances, _ = cKDTree(points).query(points, k=k + 1)  # the first neighbour is the point itself
    mean = distances[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


def voxel_representatives(points: np.ndarray, voxel: float) -> np.ndarray:
    """(K,) bool: for each occupied voxel of edge ``voxel``, the point nearest the mean of the
    points in it. Real Gaussians are kept (not voxel means) so that colours and normals follow."""
    points = np.asarray(points, np.float64)
    if not len(points):
        return np.zeros(0, bool)
    _, cell = np.unique(np.floor(points / voxel).astype(np.int64), axis=0, return_inverse=True)
    cell = cell.ravel()
    counts = np.bincount(cell)
    means = np.stack([np.bincount(cell, weights=points[:, d]) for d in range(3)], axis=1) / counts[:, None]
    distance = np.linalg.norm(points - means[cell], axis=1)
    order = np.lexsort((distance, cell))  # by cell, nearest first
    first = np.ones(len(order), bool)
    first[1:] = cell[order[1:]] != cell[order[:-1]]
    keep = np.zeros(len(points), bool)
    keep[order[first]] = True
    return keep


def uniform_subsample(n: int, m: int) -> np.ndarray:
    """(n,) bool with ``m`` True at positions drawn uniformly without replacement, seeded."""
    keep = np.zeros(n, bool)
    keep[np.random.default_rng(SUBSAMPLE_SEED).choice(n, size=m, replace=False)] = True
    return keep


# --------------------------------------------------------------------------- geometry


def shortest_axes(quats: np.ndarray, log_scales: np.ndarray) -> np.ndarray:
    """(N, 3) float64 unit vectors: each Gaussian's shortest axis (``quats`` (N, 4) in (w, x, y,
    z) order, ``log_scales`` (N, 3)), the normal of the surface a flat Gaussian lies on."""
    shortest = np.argmin(np.asarray(log_scales), axis=1)
    return np.take_along_axis(quat_matrices(quats), shortest[:, None, None], axis=2)[:, :, 0]


def oriented_normals(quats: np.ndarray, log_scales: np.ndarray, means: np.ndarray,
                     view_centres: np.ndarray, seen_weight: np.ndarray) -> np.ndarray:
    """(N, 3) float32 unit normals: each Gaussian's shortest axis, flipped to face the side its
    views saw it from (``view_centres`` (N, 3), the weighted mean of their camera centres).
    Gaussians no view saw (``seen_weight`` 0) keep the axis's sign as stored."""
    normals = shortest_axes(quats, log_scales)
    towards = np.einsum("ij,ij->i", normals, np.asarray(view_centres, np.float64) - means)
    flip = (towards < 0) & (np.asarray(seen_weight) > 0)
    normals[flip] *= -1
    return normals.astype(np.float32)


@dataclass(frozen=True)
class TargetPose:
    """The target's centroid and principal axes, and its box in those axes.

    Attributes
    ----------
    centroid : (3,) mean of the points
    axes : (3, 3) rotation whose columns are the principal axes, largest variance first
        (x, y; z = x × y); each of x and y has its largest component positive
    quaternion : (4,) the same rotation as (x, y, z, w)
    box_centre, box_size : (3,) the bounding box of the points in those axes
    """

    centroid: np.ndarray
    axes: np.ndarray
    quaternion: np.ndarray
    box_centre: np.ndarray
    box_size: np.ndarray


def principal_pose(points: np.ndarray, min_size: float = 1e-3) -> Optional[TargetPose]:
    """The pose of ``points`` (K, 3); None for an empty target."""
    from scipy.spatial.transform import Rotation

    points = np.asarray(points, np.float64).reshape(-1, 3)
    if not len(points):
        return None
    centroid = points.mean(axis=0)
    centred = points - centroid
    # einsum, not @: BLAS would spread these thin products over threads, which on a busy machine
    # costs 6x (measured 190 ms against 30 ms for 240k points on 2 shared cores).
    _, vectors = np.linalg.eigh(np.einsum("ni,nj->ij", centred, centred))  # ascending eigenvalues
    x, y = vectors[:, 2], vectors[:, 1]
    x, y = x * np.sign(x[np.argmax(np.abs(x))]), y * np.sign(y[np.argmax(np.abs(y))])
    axes = np.stack([x, y, np.cross(x, y)], axis=1)
    local = np.einsum("ni,ij->nj", centred, axes)
    low, high = local.min(axis=0), local.max(axis=0)
    return TargetPose(centroid=centroid, axes=axes, quaternion=Rotation.from_matrix(axes).as_quat(),
                      box_centre=centroid + axes @ ((low + high) / 2), box_size=np.maximum(high - low, min_size))
