"""From a query's selection to the clouds a robot receives: target and background Gaussians.

Kept apart from the node so that ``pairgs query`` and the node publish the same points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class TargetSplit:
    """Indices of the Gaussians published as target and as background.

    Attributes
    ----------
    target : (K,) int64, sorted
        Selected Gaussians that pass the output filters.
    background : (B,) int64, sorted
        Every other Gaussian that passes them.
    """

    target: np.ndarray
    background: np.ndarray


def split_selection(selected: np.ndarray, n: int, keep: Optional[np.ndarray] = None) -> TargetSplit:
    """Target and background of ``n`` Gaussians for the selected indices ``selected`` (K,);
    ``keep`` (n,) bool restricts both (e.g. ``opacity >= min_opacity``)."""
    mask = np.zeros(n, bool)
    mask[np.asarray(selected, np.int64)] = True
    keep = np.ones(n, bool) if keep is None else np.asarray(keep, bool)
    return TargetSplit(target=np.flatnonzero(mask & keep), background=np.flatnonzero(~mask & keep))
