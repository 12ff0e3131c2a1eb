"""SAM's automatic mask generator in LangSplat's four-level form, on the ``segment-anything``
package's model classes (which load the official ``.pth`` checkpoints).

The generator is written here rather than taken from the package because LangSplat's needs a
different one (its fork returns four levels) and because filtering on predicted IoU *before*
upscaling the masks saves most of the decode time on a CPU. Steps 1–4 of the filter chain
(``shared/PREPROCESS.md``) depend only on the prediction, not on the level, so they run once per
prediction; the levels part at step 5 (:mod:`.levels`). The results are LangSplat's.

:class:`MaskGenerator` is the interface the preprocessing driver uses; tests put scripted
masks behind it.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from typing import Callable, Dict, List, Optional, Protocol, Tuple

import numpy as np
import torch

from ..errors import PairGSError
from ..params import Interval
from . import require_weights
from .levels import (
    MIN_REGION_AREA,
    LevelMasks,
    MaskSet,
    filter_level,
    nms_within_crop,
    split_levels,
)

#: official checkpoint file of each SAM model (segment-anything's release)
SAM_CHECKPOINTS = {"vit_h": "sam_vit_h_4b8939.pth", "vit_l": "sam_vit_l_0b3195.pth",
                   "vit_b": "sam_vit_b_01ec64.pth"}
_EXTRA_MODELS: Dict[str, Tuple[Callable[[], torch.nn.Module], str]] = {}


def register_sam_model(name: str, build: Callable[[], torch.nn.Module], checkpoint_name: str) -> None:
    """Make ``--sam-model name`` build ``build()`` (an uninitialised ``segment_anything.modeling.Sam``)
    and name ``checkpoint_name`` as its file in errors: other sizes, and small models for tests."""
    _EXTRA_MODELS[name] = (build, checkpoint_name)


def sam_model_names() -> List[str]:
    return sorted(SAM_CHECKPOINTS) + sorted(_EXTRA_MODELS)


def sam_checkpoint_name(model: str) -> str:
    """The official file name of ``model``'s weights."""
    if model in _EXTRA_MODELS:
        return _EXTRA_MODELS[model][1]
    if model not in SAM_CHECKPOINTS:
        raise PairGSError(f"--sam-model {model!r} is not one of {', '.join(sam_model_names())}")
    return SAM_CHECKPOINTS[model]


def check_sam_checkpoint(model: str, checkpoint: Optional[str]) -> str:
    """The checkpoint path, or a one-line error naming the flag and the official file."""
    return require_weights("--sam-checkpoint", checkpoint,
                           f"the SAM {model} weights {sam_checkpoint_name(model)} from the segment-anything release")


def load_sam(model: str, checkpoint: str, device: torch.device) -> torch.nn.Module:
    """SAM ``model`` with the weights of a local ``checkpoint`` (a state dict, loaded without
    running pickled code), on ``device``, in eval mode."""
    checkpoint = check_sam_checkpoint(model, checkpoint)
    sam = _build_sam(model)
    official = sam_checkpoint_name(model)
    try:
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        raise PairGSError(f"--sam-checkpoint: not a SAM {model} checkpoint like {official} (torch cannot load "
                          f"it as plain tensors: {type(exc).__name__})", checkpoint) from None
    try:
        sam.load_state_dict(state)
    except Exception as exc:  # a dict of other tensors, or not a dict at all
        fits = [name for name in sam_model_names() if name != model and _fits(name, state)]
        if fits:
            raise PairGSError(f"--sam-checkpoint: checkpoint is {fits[0]}, not {model}; pass --sam-model {fits[0]}",
                              checkpoint) from None
        reason = " ".join(str(exc).split())[:160]
        raise PairGSError(f"--sam-checkpoint: not a SAM {model} checkpoint like {official} ({reason})",
                          checkpoint) from None
    return sam.to(device).eval()


def _build_sam(model: str) -> torch.nn.Module:
    """SAM ``model``, uninitialised (on the ``meta`` device inside ``with torch.device("meta")``)."""
    if model in _EXTRA_MODELS:
        return _EXTRA_MODELS[model][0]()
    from segment_anything import sam_model_registry

    return sam_model_registry[model]()


def _fits(model: str, state) -> bool:
    """Whether the tensors of ``state`` are exactly those of SAM ``model`` (by name and shape);
    the model is built on the ``meta`` device, so that trying vit_h allocates nothing."""
    if not isinstance(state, dict):
        return False
    with torch.device("meta"):
        expected = _build_sam(model).state_dict()
    return expected.keys() == state.keys() and all(
        getattr(state[name], "shape", None) == tensor.shape for name, tensor in expected.items())


def sam_description(model: str, checkpoint: Optional[str], settings: "SamSettings") -> Dict:
    """What meta.json records about the mask generator."""
    return {"model": f"sam:{model}", "checkpoint": os.path.basename(checkpoint or ""), **asdict(settings)}


@dataclass(frozen=True)
class SamSettings:
    """The automatic generator's settings (LangSplat's by default).

    Attributes
    ----------
    points_per_side : int
        Prompt grid of points_per_side² points, in the image and in every crop.
    crop_layers : int
        0: the image only; 1: also a 2 × 2 grid of overlapping crops (LangSplat); n: 4ⁿ more.
    pred_iou_thresh, stability_thresh : float
        Keep predicted IoU > pred_iou_thresh, stability ≥ stability_thresh (0 disables a test).
    points_per_batch : int
    min_region_area : int
        Holes and islands smaller than this are filled / removed.
    """

    points_per_side: int = 32
    crop_layers: int = 1
    pred_iou_thresh: float = 0.7
    stability_thresh: float = 0.85
    points_per_batch: int = 64
    min_region_area: int = MIN_REGION_AREA
    stability_offset: float = 1.0
    crop_overlap: float = 512 / 1500

    def __post_init__(self):
        Interval("int", 1, 256).check("--points-per-side", self.points_per_side)
        Interval("int", 0, 3).check("--crop-layers", self.crop_layers)
        Interval("float", 0, 1).check("--pred-iou-thresh", self.pred_iou_thresh)
        Interval("float", 0, 1).check("--stability-thresh", self.stability_thresh)
        Interval("int", 1, 4096).check("points_per_batch", self.points_per_batch)
        Interval("int", 0, 10 ** 7).check("min_region_area", self.min_region_area)


class MaskGenerator(Protocol):
    """Makes the four levels of masks of one image."""

    #: what produced the masks, for meta.json (e.g. {"model": "sam:vit_h", ...})
    description: Dict

    def generate(self, image: np.ndarray, stem: str) -> LevelMasks:
        """Masks of an (H, W, 3) uint8 RGB image at levels default, s, m, l, before LangSplat's
        second NMS; ``stem`` names the view."""


class SamMaskGenerator:
    """LangSplat's four-level automatic mask generation with a SAM model.

    Parameters
    ----------
    sam : segment_anything.modeling.Sam
    settings : SamSettings
    description : dict
        Recorded in meta.json (:func:`sam_description`).
    progress : bool
        A progress bar over the prompt batches of each image.
    """

    def __init__(self, sam, settings: SamSettings = SamSettings(), description: Optional[Dict] = None,
                 progress: bool = False):
        from segment_anything import SamPredictor
        from segment_anything.utils.amg import build_all_layer_point_grids

        self.sam = sam
        self.settings = settings
        self.description = dict(description or asdict(settings))
        self.progress = progress
        self._predictor = SamPredictor(sam)
        self._grids = build_all_layer_point_grids(settings.points_per_side, settings.crop_layers, 1)

    @torch.no_grad()
    def generate(self, image: np.ndarray, stem: str = "") -> LevelMasks:
        from segment_anything.utils.amg import generate_crop_boxes
        from tqdm import tqdm

        shape = image.shape[:2]
        crops, layers = generate_crop_boxes(shape, self.settings.crop_layers, self.settings.crop_overlap)
        per_level: List[List[MaskSet]] = [[] for _ in range(4)]
        batches = sum(-(-len(self._grids[layer]) // self.settings.points_per_batch) for layer in layers)
        with tqdm(total=batches, desc=f"masks {stem}".strip(), unit="batch", leave=False,
                  disable=not self.progress) as bar:
            for crop, layer in zip(crops, layers):
                candidates = self._crop_candidates(image, crop, layer, bar)
                for level, masks in zip(per_level, split_levels(candidates)):
                    level.append(nms_within_crop(masks))
        return tuple(filter_level(level, shape, self.settings.min_region_area) for level in per_level)

    def _crop_candidates(self, image, crop, layer, bar) -> MaskSet:
        """Steps 1–4 for every prediction of one crop: the masks that pass, in image coordinates."""
        x0, y0, x1, y1 = crop
        predictor, settings = self._predictor, self.settings
        predictor.set_image(np.ascontiguousarray(image[y0:y1, x0:x1]))
        size = (y1 - y0, x1 - x0)
        points = self._grids[layer] * np.array(size)[None, ::-1]
        found = []
        for start in range(0, len(points), settings.points_per_batch):
            batch = points[start:start + settings.points_per_batch]
            found.append(self._batch_candidates(batch, crop, image.shape[:2]))
            bar.update(1)
        predictor.reset_image()
        return MaskSet.concat(found, image.shape[:2])

    def _batch_candidates(self, points, crop, shape) -> MaskSet:
        from segment_anything.utils.amg import (
            batched_mask_to_box,
            calculate_stability_score,
            is_box_near_crop_edge,
        )

        predictor, sam, settings = self._predictor, self.sam, self.settings
        device = predictor.device
        coords = torch.as_tensor(predictor.transform.apply_coords(points, predictor.original_size),
                                 dtype=torch.float32, device=device)[:, None, :]
        labels = torch.ones(coords.shape[:2], dtype=torch.int, device=device)
        sparse_prompt, dense_prompt = sam.prompt_encoder(points=(coords, labels), boxes=None, masks=None)
        low_res, iou = sam.mask_decoder(image_embeddings=predictor.features,
                                        image_pe=sam.prompt_encoder.get_dense_pe(),
                                        sparse_prompt_embeddings=sparse_prompt,
                                        dense_prompt_embeddings=dense_prompt, multimask_output=True)
        n_out = iou.shape[1]
        low_res, iou = low_res.flatten(0, 1), iou.flatten(0, 1)  # point-major, as SAM orders them
        # step 1 before upscaling: the rest is then decoded only for the masks that pass it
        keep = torch.nonzero(iou > settings.pred_iou_thresh if settings.pred_iou_thresh > 0
                             else torch.ones_like(iou, dtype=torch.bool)).flatten()
        x0, y0, x1, y1 = crop
        crop_area = float((x1 - x0) * (y1 - y0))
        found = []
        for chunk in keep.split(16):  # bounded memory: 16 full-size logit maps at a time
            logits = sam.postprocess_masks(low_res[chunk][:, None], predictor.input_size,
                                           predictor.original_size)[:, 0]
            stability = calculate_stability_score(logits, sam.mask_threshold, settings.stability_offset)
            passed = stability >= settings.stability_thresh if settings.stability_thresh > 0 \
                else torch.ones_like(stability, dtype=torch.bool)
            masks = logits > sam.mask_threshold
            boxes = batched_mask_to_box(masks)
            passed &= ~is_box_near_crop_edge(boxes, list(crop), [0, 0, shape[1], shape[0]])
            passed &= masks.flatten(1).any(1)  # an empty mask passes only with the tests disabled; it has no crop
            index = torch.nonzero(passed).flatten()
            if len(index) == 0:
                continue
            boxes_np = boxes[index].cpu().numpy().astype(np.int64)
            masks_np = masks[index].cpu().numpy()
            patches = tuple(m[b[1]:b[3] + 1, b[0]:b[2] + 1].copy() for m, b in zip(masks_np, boxes_np))
            flat = chunk[index].cpu().numpy()
            found.append(MaskSet(shape, boxes_np + np.array([x0, y0, x0, y0]), patches,
                                 iou[chunk[index]].float().cpu().numpy(), stability[index].float().cpu().numpy(),
                                 np.full(len(index), crop_area), flat % n_out))
        return MaskSet.concat(found, shape)
