"""``pairgs preprocess``: images to LangSplat language features (SAM masks + OpenCLIP features).

``views`` (the images: found, or rendered from the Gaussians), ``masks`` (SAM's automatic mask
generator, LangSplat's four levels), ``levels`` (masks, the filter chain, the second NMS,
painting, global ids), ``clip`` (mask crops, OpenCLIP image features), ``run`` (the driver).
The algorithm is ``shared/PREPROCESS.md``'s (LangSplat's preprocessing).
"""

from __future__ import annotations

import os
from typing import Optional

from ..errors import PairGSError


def require_weights(flag: str, checkpoint: Optional[str], expected: str) -> str:
    """The local weights file given as ``flag``, or a one-line error naming the flag and the
    ``expected`` official file (nothing is ever downloaded)."""
    if not checkpoint:
        raise PairGSError(f"{flag} is required: {expected}; nothing is downloaded")
    if not os.path.isfile(checkpoint):
        raise PairGSError(f"{flag}: no such file (expected {expected}; nothing is downloaded)", checkpoint)
    return checkpoint
