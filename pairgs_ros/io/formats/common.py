"""Small pieces the splat readers share: bounded file reads and undoing 8-bit opacities."""

from __future__ import annotations

import numpy as np

from ...errors import PairGSError

#: the largest splat file (or SOG plane) read into memory; far above any real scene's
MAX_FILE_BYTES = 8 << 30


def read_bytes(path: str, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of ``path``; one-line PairGSError when it is missing, unreadable or over ``limit``."""
    try:
        with open(path, "rb") as handle:
            data = handle.read(limit + 1)
    except FileNotFoundError:
        raise PairGSError("no such file", path) from None
    except IsADirectoryError:
        raise PairGSError("is a folder, expected a file", path) from None
    except OSError as exc:
        raise PairGSError(f"cannot read ({exc.strerror or exc})", path) from None
    if len(data) > limit:
        raise PairGSError(f"larger than the {limit >> 20} MiB this reader accepts", path)
    return data


def opacity_logits(opacity: np.ndarray, levels: int = 255) -> np.ndarray:
    """Logits of opacities quantised to ``levels`` steps in [0, 1].

    The ends are pulled half a step inside (0 -> 0.5/levels, 1 -> 1 - 0.5/levels): a stored 0
    or 1 only says the opacity lies within that step of it, and a finite logit keeps the
    written PLY usable by every tool.
    """
    half = 0.5 / levels
    p = np.clip(np.asarray(opacity, dtype=np.float64), half, 1.0 - half)
    return (np.log(p) - np.log1p(-p)).astype(np.float32)
