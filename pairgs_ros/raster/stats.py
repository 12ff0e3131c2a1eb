"""Per-view Gaussian statistics (PairGS stage IN for one view): ``view_stats``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import numba
import numpy as np
import torch

from ..errors import PairGSError
from ..io.cameras import Camera
from ..io.scene import GaussianScene
from . import numba_backend, torch_backend
from .conventions import (
    DEFAULT_NEAR,
    INVISIBLE,
    NOISE,
    VISIBLE_EPS,
    PreparedScene,
    as_numpy,
    depth_order,
    footprint_bounds,
    project,
    project_cpu,
)

BACKENDS = ("auto", "numba", "torch")


def resolve_device(device: Union[str, torch.device] = "auto") -> torch.device:
    """``auto`` is CUDA when available, else the CPU."""
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise PairGSError(f"unknown device {device!r} ({exc})") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise PairGSError("device 'cuda' requested but torch sees no CUDA device")
    return device


def prepare(scene: Union[GaussianScene, PreparedScene], device="auto") -> PreparedScene:
    """A PreparedScene on ``device`` (passed through when it already is one)."""
    if isinstance(scene, PreparedScene):
        return scene
    return PreparedScene.from_scene(scene, resolve_device(device))


def resolve_backend(backend: str, device: torch.device) -> str:
    if backend not in BACKENDS:
        raise PairGSError(f"unknown raster backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend == "auto":
        return "numba" if device.type == "cpu" else "torch"
    if backend == "numba" and device.type != "cpu":
        raise PairGSError("the numba backend runs on the CPU; use backend='torch' on a GPU")
    return backend


@dataclass(frozen=True)
class ViewStats:
    """Per-Gaussian and per-pixel results of compositing one view.

    Attributes
    ----------
    weight : (N,) float32
        ω_iv = Σ_p α_ip·T_ip, the Gaussian's total blending weight in the view.
    center_px : (N,) int64
        Flat index y·W + x of the projected centre; −1 behind the near plane or outside.
    max_px : (N,) int64
        Flat index of the pixel where the Gaussian's weight is largest; −1 when it contributes
        to no pixel. Equal maxima resolve to the lowest index.
    id_map : (H, W) int64
        Per pixel the Gaussian of largest weight (the front-most on ties); −1 where none.
    alpha : (H, W) float32
        Accumulated opacity 1 − T.
    rgb : (H, W, 3) float32 or None
        Σ w·colour of the degree-0 colours (black background), when requested.
    m_center, m_max, m_iv : (N,) int32 or None
        With ``mask_ids``: the mask id at the centre pixel and at the max-weight pixel (−1 for
        none), and the reconciled index of docs/method.md (IN) — INVISIBLE (−2) when ω_iv < 1e-4 or the
        centre is not in the image, NOISE (−1) when m_center ≠ m_max or m_max is none, else m_max.
    evaluations : int
        Splat-pixel evaluations done (footprint pixels reached before their pixel stopped).
    """

    weight: np.ndarray
    center_px: np.ndarray
    max_px: np.ndarray
    id_map: np.ndarray
    alpha: np.ndarray
    rgb: Optional[np.ndarray] = None
    m_center: Optional[np.ndarray] = None
    m_max: Optional[np.ndarray] = None
    m_iv: Optional[np.ndarray] = None
    evaluations: int = 0


@numba.njit(parallel=True, cache=True)
def _reconcile(mask_flat, weight, center_px, max_px, visible_eps, m_center, m_max, m_iv):
    for i in numba.prange(weight.shape[0]):
        centre = mask_flat[center_px[i]] if center_px[i] >= 0 else -1
        best = mask_flat[max_px[i]] if max_px[i] >= 0 else -1
        m_center[i] = centre
        m_max[i] = best
        if weight[i] < visible_eps or center_px[i] < 0:
            m_iv[i] = INVISIBLE
        elif centre != best or best < 0:
            m_iv[i] = NOISE
        else:
            m_iv[i] = best


def reconcile_masks(mask_ids: np.ndarray, weight: np.ndarray, center_px: np.ndarray, max_px: np.ndarray,
                    visible_eps: float = VISIBLE_EPS):
    """(m_center, m_max, m_iv), each (N,) int32, from a view's (H, W) mask-id map."""
    n = weight.shape[0]
    out = tuple(np.empty(n, np.int32) for _ in range(3))
    _reconcile(np.ascontiguousarray(mask_ids).reshape(-1).astype(np.int32, copy=False),
               np.asarray(weight, np.float32), np.asarray(center_px, np.int64), np.asarray(max_px, np.int64),
               np.float32(visible_eps), *out)
    return out


def check_mask_shape(mask_ids: np.ndarray, camera: Camera) -> np.ndarray:
    mask_ids = np.asarray(mask_ids)
    if mask_ids.shape != (camera.height, camera.width):
        raise PairGSError(f"mask map of view {camera.name!r} has shape {mask_ids.shape}, expected "
                          f"({camera.height}, {camera.width}) (height, width of the camera)")
    if not np.issubdtype(mask_ids.dtype, np.integer):
        raise PairGSError(f"mask map of view {camera.name!r} has dtype {mask_ids.dtype}, expected integers")
    return mask_ids


def composite(prepared: PreparedScene, camera: Camera, backend: str = "auto", near: float = DEFAULT_NEAR,
              with_rgb: bool = False, pixel_features: Optional[np.ndarray] = None,
              pixel_valid: Optional[np.ndarray] = None) -> dict:
    """Project and composite one view on the chosen back end; numpy outputs.

    Returns the back end's dict (weight, max_px, id_map, alpha, rgb, feature_sum, feature_weight,
    evaluations) plus center_px.
    """
    backend = resolve_backend(backend, prepared.device)
    colors = prepared.colors if with_rgb else None
    if backend == "numba":
        projected = project_cpu(prepared, camera, near)
        out = numba_backend.rasterize(projected, camera.width, camera.height,
                                      colors=None if colors is None else as_numpy(colors),
                                      pixel_features=pixel_features, pixel_valid=pixel_valid)
        out["center_px"] = projected.center_px
        return out
    device = prepared.device
    projected = project(prepared, camera, near)
    out = torch_backend.rasterize(
        depth_order(projected), projected.xy, projected.conic, projected.opacity,
        footprint_bounds(projected, camera.width, camera.height), camera.width, camera.height,
        colors=colors,
        pixel_features=None if pixel_features is None else torch.as_tensor(pixel_features, device=device),
        pixel_valid=None if pixel_valid is None else torch.as_tensor(pixel_valid, device=device))
    out = {k: as_numpy(v) if isinstance(v, torch.Tensor) else v for k, v in out.items()}
    out["center_px"] = as_numpy(projected.center_px)
    return out


def view_stats(scene: Union[GaussianScene, PreparedScene], camera: Camera, mask_ids: Optional[np.ndarray] = None,
               backend: str = "auto", near: float = DEFAULT_NEAR, with_rgb: bool = False,
               device="auto") -> ViewStats:
    """Composite ``scene`` in ``camera`` and return the per-Gaussian statistics of the view.

    Parameters
    ----------
    scene : GaussianScene or PreparedScene
        A PreparedScene avoids re-uploading the scene for every view.
    camera : Camera
    mask_ids : (H, W) int array, optional
        The view's mask-id map (−1 = no mask); adds m_center, m_max and m_iv.
    backend : {"auto", "numba", "torch"}
        ``auto`` is numba on the CPU and torch elsewhere.
    near : float
        Near plane; Gaussians at depth ≤ near are culled.
    with_rgb : bool
        Also composite the degree-0 colours.
    device : str
        Where a GaussianScene is prepared (``auto``: CUDA when available).
    """
    if mask_ids is not None:
        mask_ids = check_mask_shape(mask_ids, camera)
    prepared = prepare(scene, device)
    out = composite(prepared, camera, backend=backend, near=near, with_rgb=with_rgb)
    masks = (None, None, None)
    if mask_ids is not None:
        masks = reconcile_masks(mask_ids, out["weight"], out["center_px"], out["max_px"])
    return ViewStats(weight=out["weight"], center_px=out["center_px"], max_px=out["max_px"],
                     id_map=out["id_map"], alpha=out["alpha"], rgb=out["rgb"], m_center=masks[0],
                     m_max=masks[1], m_iv=masks[2], evaluations=out["evaluations"])
