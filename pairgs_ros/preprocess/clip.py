"""CLIP features of masks: LangSplat's crops and an OpenCLIP image tower.

A mask's crop: the RGB image with the pixels outside the mask blacked out, cut to the mask's
box, padded to a centred black square, resized bilinearly (no antialiasing, as OpenCV's
``INTER_LINEAR`` that LangSplat uses) to the model's input (224 for ViT-B-16), scaled to [0, 1]
and normalised with OpenAI's CLIP mean and std — not open_clip's own preprocessing (bicubic
resize and centre crop), which differs.
"""

from __future__ import annotations

import os
from typing import Dict, Optional, Protocol, Sequence

import numpy as np
import torch

from ..errors import PairGSError
from . import require_weights
from .levels import MaskSet

OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)
OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)
CROP_SIZE = 224
DEFAULT_MODEL = "ViT-B-16"
DEFAULT_PRETRAINED = "laion2b_s34b_b88k"


def square_crop(image: np.ndarray, patch: np.ndarray, box) -> np.ndarray:
    """(L, L, 3) uint8: the mask's box of ``image`` with the pixels outside the mask black,
    centred in a black square of side L = the box's longer side."""
    x0, y0, x1, y1 = (int(v) for v in box)
    region = image[y0:y1 + 1, x0:x1 + 1] * patch[..., None]
    h, w = patch.shape
    side = max(h, w)
    square = np.zeros((side, side, 3), dtype=np.uint8)
    top, left = (side - h) // 2, (side - w) // 2
    square[top:top + h, left:left + w] = region
    return square


def mask_crops(image: np.ndarray, masks: MaskSet, index: Sequence[int], size: int = CROP_SIZE,
               device="cpu") -> torch.Tensor:
    """(B, 3, size, size) float32 normalised crops of the masks at ``index``."""
    mean = torch.tensor(OPENAI_MEAN, device=device).view(1, 3, 1, 1)
    std = torch.tensor(OPENAI_STD, device=device).view(1, 3, 1, 1)
    crops = []
    for k in index:
        square = torch.as_tensor(square_crop(image, masks.patches[k], masks.boxes[k]), device=device)
        square = square.permute(2, 0, 1)[None].float() / 255.0
        crops.append(torch.nn.functional.interpolate(square, size=(size, size), mode="bilinear",
                                                     align_corners=False, antialias=False))
    if not crops:
        return torch.zeros((0, 3, size, size), device=device)
    return (torch.cat(crops) - mean) / std


class CropEncoder(Protocol):
    """Encodes normalised mask crops."""

    #: encoder identifier for meta.json, e.g. ``openclip:ViT-B-16/laion2b_s34b_b88k``
    name: str
    dim: int
    #: the crops' side in pixels
    input_size: int
    device: torch.device
    #: what was loaded, for meta.json
    description: Dict

    def encode(self, crops: torch.Tensor) -> np.ndarray:
        """(B, dim) float32 L2-normalised features of (B, 3, S, S) crops."""


def official_clip_file(model: str, pretrained: str) -> str:
    """Where the official weights of an OpenCLIP model/tag are published, for error messages."""
    import open_clip

    config = open_clip.get_pretrained_cfg(model, pretrained) or {}
    repo = (config.get("hf_hub") or "").rstrip("/")
    if repo:
        return f"open_clip_pytorch_model.bin (or open_clip_model.safetensors) of the Hugging Face repository {repo}"
    return f"an OpenCLIP checkpoint of {model}/{pretrained}"


def clip_description(model: str, pretrained: str, checkpoint: Optional[str]) -> Dict:
    """What meta.json records about the CLIP weights."""
    return {"model": model, "pretrained": pretrained, "checkpoint": os.path.basename(checkpoint or "")}


def check_clip_checkpoint(model: str, pretrained: str, checkpoint: Optional[str]) -> str:
    """The checkpoint path, or a one-line error naming the flag and the official file."""
    return require_weights("--clip-checkpoint", checkpoint, official_clip_file(model, pretrained))


class OpenCLIPImageEncoder:
    """The image tower of an OpenCLIP model with weights from a local file (never downloaded).

    Parameters
    ----------
    model : str
        OpenCLIP architecture, e.g. ``ViT-B-16``.
    pretrained : str
        The tag of the weights the file holds (recorded in meta.json; queries need the same).
    checkpoint : str
        Local weights file (``open_clip_pytorch_model.bin`` or ``.safetensors``).
    device : torch.device
    """

    def __init__(self, model: str = DEFAULT_MODEL, pretrained: str = DEFAULT_PRETRAINED,
                 checkpoint: Optional[str] = None, device="cpu"):
        try:
            import open_clip
        except ImportError as exc:
            raise PairGSError(f"pairgs preprocess needs open_clip_torch ({exc})") from None
        check_clip_checkpoint(model, pretrained, checkpoint)
        try:
            clip = open_clip.create_model(model, pretrained=checkpoint, device=device)
        except Exception as exc:  # open_clip raises many types for a bad file or an unknown model
            reason = " ".join(str(exc).split())[:200]
            raise PairGSError(f"--clip-checkpoint: cannot load OpenCLIP {model} weights "
                              f"({type(exc).__name__}: {reason})", checkpoint) from None
        self._model = clip.eval()
        self.device = torch.device(device)
        size = getattr(clip.visual, "image_size", CROP_SIZE)
        self.input_size = int(size[0] if isinstance(size, (tuple, list)) else size)
        self.name = f"openclip:{model}/{pretrained}"
        self.description = clip_description(model, pretrained, checkpoint)
        with torch.no_grad():
            probe = torch.zeros((1, 3, self.input_size, self.input_size), device=self.device)
            self.dim = int(clip.encode_image(probe).shape[-1])

    @torch.no_grad()
    def encode(self, crops: torch.Tensor) -> np.ndarray:
        features = self._model.encode_image(crops.to(self.device)).float()
        return torch.nn.functional.normalize(features, dim=-1).cpu().numpy()


def encode_masks(image: np.ndarray, masks: MaskSet, encoder: CropEncoder, batch_size: int = 32) -> np.ndarray:
    """(M, dim) float32 features of ``masks`` in order. Identical masks (the same mask kept at
    several levels) are encoded once."""
    first: Dict[bytes, int] = {}
    source = np.empty(len(masks), np.int64)
    for k, (patch, box) in enumerate(zip(masks.patches, masks.boxes)):
        source[k] = first.setdefault(box.tobytes() + np.packbits(patch).tobytes(), k)
    unique = np.unique(source)
    out = np.zeros((len(masks), encoder.dim), np.float32)
    for start in range(0, len(unique), batch_size):
        chunk = unique[start:start + batch_size]
        out[chunk] = encoder.encode(mask_crops(image, masks, chunk, encoder.input_size, encoder.device))
    return out[source]
