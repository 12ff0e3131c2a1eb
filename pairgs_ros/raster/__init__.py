"""Rasterization statistics (PairGS stage IN) and rendering.

``view_stats`` composites one view and returns per-Gaussian contributions; ``gather_views``
streams all views of a scene into compact (N, V) arrays and lifts mask features to Gaussians;
``render`` draws a view (or a subset of it) for pictures and evaluation. Two back ends share one
contract (:mod:`.conventions`): numba on the CPU, pure torch on any device.
"""

from .conventions import INVISIBLE, NOISE, PreparedScene
from .multiview import MultiViewStats, ViewInput, gather_views
from .render import overlay, render, save_png, write_overlay_png
from .stats import ViewStats, prepare, reconcile_masks, view_stats

__all__ = ["INVISIBLE", "NOISE", "MultiViewStats", "PreparedScene", "ViewInput", "ViewStats", "gather_views",
           "overlay", "prepare", "reconcile_masks", "render", "save_png", "view_stats", "write_overlay_png"]
