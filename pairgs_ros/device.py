"""The torch device a run uses: ``resolve_device("auto")`` and its checks."""

from __future__ import annotations

from typing import Union

import torch

from .errors import PairGSError


def resolve_device(device: Union[str, torch.device] = "auto") -> torch.device:
    """``auto`` is CUDA when available, else the CPU; PairGSError for an unknown device or a
    CUDA device torch cannot use."""
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise PairGSError(f"unknown device {device!r} ({exc})") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise PairGSError("device 'cuda' requested but torch sees no CUDA device")
    return device
