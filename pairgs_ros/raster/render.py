"""Pictures: ``render`` a view (or a subset of its Gaussians) and selection overlays as PNG."""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence, Tuple, Union

import numpy as np
import torch

from ..errors import PathLike
from ..io.atomic import atomic_path
from ..io.cameras.camera import Camera
from ..io.scene import GaussianScene
from .conventions import DEFAULT_NEAR, PreparedScene
from .stats import composite, prepare


def render(scene: Union[GaussianScene, PreparedScene], camera: Camera, subset=None, backend: str = "auto",
           device="auto", near: float = DEFAULT_NEAR, colors: Optional[np.ndarray] = None
           ) -> Tuple[np.ndarray, np.ndarray]:
    """(rgb (H, W, 3), alpha (H, W)) float32 of the degree-0 colours on a black background.

    ``subset`` (indices or an (N,) bool mask) renders only those Gaussians, as the evaluation
    protocol does for a selection; the others are not drawn at all (they do not occlude).
    ``colors`` (N, 3) in [0, 1] replaces the scene's colours (e.g. one colour per cluster).
    """
    prepared = prepare(scene, device)
    if colors is not None:
        prepared = dataclasses.replace(prepared, colors=torch.as_tensor(
            np.asarray(colors, np.float32).reshape(len(prepared), 3), device=prepared.device))
    if subset is not None:
        index = np.asarray(subset)
        if index.dtype == bool:
            index = np.nonzero(index)[0]
        prepared = prepared.subset(torch.as_tensor(index, dtype=torch.int64, device=prepared.device))
    out = composite(prepared, camera, backend=backend, near=near, with_rgb=True)
    return out.rgb, out.alpha


def save_png(path: PathLike, image: np.ndarray) -> None:
    """Write an (H, W, 3) float image in [0, 1] (or uint8) as PNG, atomically."""
    from PIL import Image

    array = np.asarray(image)
    if array.dtype != np.uint8:
        array = np.clip(np.round(array * 255), 0, 255).astype(np.uint8)
    with atomic_path(path) as tmp:
        Image.fromarray(array).save(tmp, format="PNG")


def overlay(rgb: np.ndarray, alpha: np.ndarray, selection_alpha: np.ndarray,
            color: Sequence[float] = (1.0, 0.15, 0.1), strength: float = 0.65,
            background: Sequence[float] = (0.12, 0.12, 0.12)) -> np.ndarray:
    """The full render over ``background`` with the selection's coverage tinted in ``color``."""
    base = rgb + (1.0 - alpha)[..., None] * np.asarray(background, np.float32)
    tint = strength * selection_alpha[..., None]
    return base * (1.0 - tint) + tint * np.asarray(color, np.float32)


def write_overlay_png(path: PathLike, scene: Union[GaussianScene, PreparedScene], camera: Camera,
                      selection, color: Sequence[float] = (1.0, 0.15, 0.1), backend: str = "auto",
                      device="auto", selection_alpha: Optional[np.ndarray] = None,
                      caption: Optional[str] = None) -> None:
    """Render ``camera`` and write it with the Gaussians in ``selection`` tinted over it, and
    ``caption`` under it."""
    prepared = prepare(scene, device)
    rgb, alpha = render(prepared, camera, backend=backend)
    if selection_alpha is None:
        _, selection_alpha = render(prepared, camera, subset=selection, backend=backend)
    picture = overlay(rgb, alpha, selection_alpha, color=color)
    if caption is not None:
        from ..pictures import with_caption

        picture = with_caption(picture, caption)
    save_png(path, picture)
