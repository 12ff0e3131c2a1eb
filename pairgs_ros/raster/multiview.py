"""All views of a scene: compact (N, V) statistics and mask features lifted to Gaussians.

Views are composited one at a time (a view's pixels are dropped once its per-Gaussian columns
are filled), so peak memory is the (N, V) arrays plus one view's buffers.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import List, Optional, Sequence, Union

import numba
import numpy as np
from tqdm import tqdm

from ..errors import PairGSError, check_cancel
from ..io.cameras import Camera
from ..io.scene import GaussianScene
from .conventions import DEFAULT_NEAR, INVISIBLE, PreparedScene
from .stats import check_mask_shape, composite, prepare, reconcile_masks

LIFT_VARIANTS = ("full", "fast")
_INT16_MAX = np.iinfo(np.int16).max


@dataclass(frozen=True)
class ViewInput:
    """One view: its camera, optionally its mask-id map and the mask features.

    Attributes
    ----------
    camera : Camera
    mask_ids : (H, W) int, optional
        Local mask id per pixel (−1 = none), at the camera's resolution.
    features : (M, D) float32, optional
        Feature of each local mask id (e.g. PCA-reduced CLIP features); needed for lifting.
    """

    camera: Camera
    mask_ids: Optional[np.ndarray] = None
    features: Optional[np.ndarray] = None


@dataclass(frozen=True)
class MultiViewStats:
    """Per-Gaussian, per-view quantities the later PairGS stages need.

    Attributes
    ----------
    weight : (N, V) float32
        ω_iv.
    m_iv : (N, V) int16
        Reconciled mask index (NOISE −1, INVISIBLE −2); −2 everywhere for views without masks.
    m_center : (N, V) int16
        Mask id at the projected centre (−1 none), for the centre-index-only ablation.
    id_maps : list of (H, W) int32
        Per view the Gaussian of largest weight per pixel (−1 none); empty unless kept.
    names : list of str
    lifted : (N, D) float32 or None
        Lifted mask features (weighted mean; zeros where no view gave one).
    lifted_weight : (N,) float32 or None
        The total weight behind each lifted feature (0 = no feature).
    evaluations : int
        Splat-pixel evaluations over all views.
    seconds : float
    """

    weight: np.ndarray
    m_iv: np.ndarray
    m_center: np.ndarray
    id_maps: List[np.ndarray]
    names: List[str]
    lifted: Optional[np.ndarray] = None
    lifted_weight: Optional[np.ndarray] = None
    evaluations: int = 0
    seconds: float = 0.0

    @property
    def visible(self) -> np.ndarray:
        """(N, V) bool: not INVISIBLE."""
        return self.m_iv != INVISIBLE


@numba.njit(parallel=True, cache=True)
def _lift_centres(m_iv, m_center, weight, features, lifted, lifted_weight):
    """PairGS-Fast: add ω_iv · F_v(mask at the centre) for visible centres that have a mask."""
    for i in numba.prange(weight.shape[0]):
        if m_iv[i] != INVISIBLE and m_center[i] >= 0:
            w = weight[i]
            lifted_weight[i] += w
            for c in range(features.shape[1]):
                lifted[i, c] += w * features[m_center[i], c]


def _pixel_features(view: ViewInput):
    mask = view.mask_ids
    features = np.asarray(view.features, dtype=np.float32)
    valid = mask >= 0
    if not len(features):  # no mask in this view (_check_view saw none): it contributes nothing
        return np.zeros(mask.shape + features.shape[1:], np.float32), valid
    return features[np.where(valid, mask, 0)], valid


def _check_view(view: ViewInput, lift: Optional[str]) -> Optional[np.ndarray]:
    if view.mask_ids is None:
        if lift is not None:
            raise PairGSError(f"view {view.camera.name!r}: lifting needs a mask map and features")
        return None
    mask = check_mask_shape(view.mask_ids, view.camera)
    top = int(mask.max()) if mask.size else -1
    if top > _INT16_MAX:
        raise PairGSError(f"view {view.camera.name!r}: {top + 1} masks exceed the int16 mask index")
    if lift is not None:
        if view.features is None or np.ndim(view.features) != 2:
            raise PairGSError(f"view {view.camera.name!r}: lifting needs an (M, D) feature table")
        if top >= len(view.features):
            raise PairGSError(f"view {view.camera.name!r}: mask id {top} beyond the {len(view.features)} "
                              "feature rows")
    return mask


def gather_views(scene: Union[GaussianScene, PreparedScene], views: Sequence[ViewInput],
                 lift: Optional[str] = None, backend: str = "auto", device="auto",
                 near: float = DEFAULT_NEAR, keep_id_maps: bool = True, progress: bool = True,
                 cancel: Optional[threading.Event] = None) -> MultiViewStats:
    """Composite every view and collect (N, V) weights and mask indices, lifting if asked.

    Parameters
    ----------
    scene : GaussianScene or PreparedScene
    views : sequence of ViewInput
        Items are read once, in order: a lazy sequence keeps only one view's masks in memory.
    lift : {None, "full", "fast"}
        ``full`` (PairGS): F_i = Σ_v Σ_p w_ip F_v(M_v(p)) / Σ_v Σ_p w_ip over pixels that have a
        mask. ``fast`` (PairGS-Fast): F_i = Σ_v ω_iv F_v(m_center) / Σ_v ω_iv over views where
        the centre is visible and has a mask.
    cancel : threading.Event, optional
        When set, the loop stops before the next view with BuildCancelled.
    """
    if lift is not None and lift not in LIFT_VARIANTS:
        raise PairGSError(f"unknown lifting variant {lift!r}; choose one of {', '.join(LIFT_VARIANTS)}")
    prepared = prepare(scene, device)
    n, n_views = len(prepared), len(views)
    if n_views == 0:
        raise PairGSError("no views to composite")
    started = time.perf_counter()
    # Filled one view (row) at a time, transposed to (N, V) at the end: writing columns of an
    # (N, V) array costs a cache miss per Gaussian and per array.
    weight = np.zeros((n_views, n), np.float32)
    m_iv = np.full((n_views, n), INVISIBLE, np.int16)
    m_center = np.full((n_views, n), -1, np.int16)
    id_maps, names = [], []
    lifted = lifted_weight = None
    evaluations = 0
    for v, view in enumerate(tqdm(views, total=n_views, desc="IN: rasterize views", unit="view",
                                  disable=not progress, leave=False)):
        check_cancel(cancel)
        mask = _check_view(view, lift)
        pixel_features = pixel_valid = None
        if lift == "full":
            pixel_features, pixel_valid = _pixel_features(view)
        out = composite(prepared, view.camera, backend=backend, near=near,
                        pixel_features=pixel_features, pixel_valid=pixel_valid)
        weight[v] = out["weight"]
        evaluations += out["evaluations"]
        names.append(view.camera.name)
        if keep_id_maps:
            id_maps.append(out["id_map"].astype(np.int32, copy=False))
        if mask is None:
            continue
        centre, _, reconciled = reconcile_masks(mask, out["weight"], out["center_px"], out["max_px"])
        m_iv[v] = reconciled
        m_center[v] = centre
        if lift is None:
            continue
        if lifted is None:
            lifted = np.zeros((n, np.shape(view.features)[1]), np.float32)
            lifted_weight = np.zeros(n, np.float32)
        if lift == "full":
            lifted += out["feature_sum"]
            lifted_weight += out["feature_weight"]
        else:
            _lift_centres(reconciled, centre, out["weight"], np.asarray(view.features, np.float32),
                          lifted, lifted_weight)
    if lifted is not None:
        has = lifted_weight > 0
        lifted[has] /= lifted_weight[has, None]
    return MultiViewStats(weight=np.ascontiguousarray(weight.T), m_iv=np.ascontiguousarray(m_iv.T),
                          m_center=np.ascontiguousarray(m_center.T), id_maps=id_maps, names=names,
                          lifted=lifted, lifted_weight=lifted_weight, evaluations=evaluations,
                          seconds=time.perf_counter() - started)
