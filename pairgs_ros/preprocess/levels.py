"""LangSplat's four SAM levels: the masks of one image, the per-level filter chain, the second
NMS, painting and global ids (``shared/PREPROCESS.md``, "SAM: one run, four levels" onwards).

Masks are kept as the patch of their bounding box (:class:`MaskSet`), not as full images: an
automatic run holds thousands of candidates, and a 1080p boolean mask is 1.5 MB.

Order matters, because later masks overwrite earlier ones when a level is painted: every NMS
here keeps its survivors in decreasing score, equal scores in their previous order (stable), as
SAM's generator does (its survivors come out of ``batched_nms`` in score order).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np
import torch
from scipy import ndimage, sparse
from torchvision.ops import nms

from ..errors import PairGSError
from ..io.features import LEVEL_NAMES

BOX_NMS = 0.7
CROP_NMS = 0.7
MIN_REGION_AREA = 100
#: LangSplat's second NMS (its ``masks_update(iou_thr=0.8, score_thr=0.7, inner_thr=0.5)``)
SECOND_IOU = 0.8
SECOND_SCORE = 0.7
NESTED_INSIDE = 0.85
NESTED_COVER = 0.5
FALLBACK_KEEP = 3

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True, eq=False)
class MaskSet:
    """M binary masks of one (H, W) image, each stored as the patch of its bounding box.

    Attributes
    ----------
    shape : (H, W)
    boxes : (M, 4) int64
        x0, y0, x1, y1 of each mask's bounding box, inclusive, in image pixels.
    patches : tuple of M bool arrays
        Patch k is (y1 − y0 + 1, x1 − x0 + 1): the mask inside its box.
    predicted_iou, stability : (M,) float32
        SAM's predicted IoU and stability score (1 for masks that come from elsewhere).
    crop_area : (M,) float64
        Area of the image crop the mask was predicted in (the NMS across crops prefers small).
    output : (M,) int8
        SAM multimask output 0, 1, 2 (levels s, m, l); −1 when not from SAM.
    """

    shape: Tuple[int, int]
    boxes: np.ndarray
    patches: Tuple[np.ndarray, ...]
    predicted_iou: np.ndarray
    stability: np.ndarray
    crop_area: np.ndarray
    output: np.ndarray

    def __post_init__(self):
        m = len(self.patches)
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))
        object.__setattr__(self, "patches", tuple(self.patches))
        for name, dtype in (("boxes", np.int64), ("predicted_iou", np.float32), ("stability", np.float32),
                            ("crop_area", np.float64), ("output", np.int8)):
            value = np.asarray(getattr(self, name), dtype=dtype)
            expected = (m, 4) if name == "boxes" else (m,)
            if value.shape != expected:
                raise PairGSError(f"MaskSet.{name} has shape {value.shape}, expected {expected}")
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.patches)

    @classmethod
    def empty(cls, shape: Tuple[int, int]) -> "MaskSet":
        return cls(shape, np.zeros((0, 4)), (), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))

    @classmethod
    def from_masks(cls, masks: np.ndarray, predicted_iou=None, stability=None, crop_area=None,
                   output=None) -> "MaskSet":
        """From (M, H, W) full boolean masks (none empty); per-mask fields default to 1 (scores),
        the image area and −1 (output)."""
        masks = np.asarray(masks, dtype=bool)
        if masks.ndim != 3:
            raise PairGSError(f"masks have shape {masks.shape}, expected (M, H, W)")
        m, h, w = masks.shape
        boxes, patches = [], []
        for k in range(m):
            ys, xs = np.nonzero(masks[k])
            if len(ys) == 0:
                raise PairGSError(f"mask {k} is empty")
            box = (xs.min(), ys.min(), xs.max(), ys.max())
            boxes.append(box)
            patches.append(masks[k, box[1]:box[3] + 1, box[0]:box[2] + 1].copy())

        def default(value, fill):
            return np.full(m, fill) if value is None else value

        return cls((h, w), np.array(boxes, np.int64).reshape(m, 4), tuple(patches), default(predicted_iou, 1.0),
                   default(stability, 1.0), default(crop_area, float(h * w)), default(output, -1))

    def take(self, index) -> "MaskSet":
        """The masks at ``index`` (an int array or a boolean mask), in that order."""
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.nonzero(index)[0]
        index = index.astype(np.int64).reshape(-1)
        return MaskSet(self.shape, self.boxes[index], tuple(self.patches[i] for i in index),
                       self.predicted_iou[index], self.stability[index], self.crop_area[index],
                       self.output[index])

    @classmethod
    def concat(cls, sets: Sequence["MaskSet"], shape: Tuple[int, int]) -> "MaskSet":
        sets = [s for s in sets if len(s)]
        if not sets:
            return cls.empty(shape)
        return cls(shape, np.concatenate([s.boxes for s in sets]), sum((s.patches for s in sets), ()),
                   *(np.concatenate([getattr(s, name) for s in sets])
                     for name in ("predicted_iou", "stability", "crop_area", "output")))

    def areas(self) -> np.ndarray:
        """(M,) int64 pixel counts."""
        return np.array([int(p.sum()) for p in self.patches], dtype=np.int64)

    def full(self, k: int) -> np.ndarray:
        """(H, W) bool: mask ``k`` in the whole image."""
        out = np.zeros(self.shape, dtype=bool)
        x0, y0, x1, y1 = self.boxes[k]
        out[y0:y1 + 1, x0:x1 + 1] = self.patches[k]
        return out

    def pixel_matrix(self) -> sparse.csr_matrix:
        """(M, H·W) sparse 0/1 matrix of the masks' pixels (row k = mask k)."""
        width = self.shape[1]
        rows, cols = [], []
        for k, (patch, (x0, y0, _, _)) in enumerate(zip(self.patches, self.boxes)):
            ys, xs = np.nonzero(patch)
            cols.append((ys + y0) * width + (xs + x0))
            rows.append(np.full(len(ys), k))
        rows = np.concatenate(rows) if rows else np.zeros(0, np.int64)
        cols = np.concatenate(cols) if cols else np.zeros(0, np.int64)
        return sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(self), self.shape[0] * width))


#: (default, s, m, l), each the masks of one level
LevelMasks = Tuple[MaskSet, MaskSet, MaskSet, MaskSet]


# --------------------------------------------------------------------------- the filter chain


def split_levels(candidates: MaskSet) -> LevelMasks:
    """Level default keeps every multimask output, s output 0, m output 1, l output 2."""
    return (candidates,) + tuple(candidates.take(candidates.output == k) for k in range(3))


def box_nms(boxes: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """Greedy box NMS (torchvision): indices kept, by decreasing score, equal scores in index order.

    Boxes are SAM's (x0, y0, x1, y1) with inclusive maxima, measured as torchvision measures
    them (area (x1 − x0)·(y1 − y0)), as SAM's generator does.
    """
    if len(boxes) == 0:
        return np.zeros(0, np.int64)
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable")
    ranks = torch.arange(len(order), 0, -1, dtype=torch.float32)  # strictly decreasing: nms keeps this order
    keep = nms(torch.as_tensor(np.asarray(boxes)[order], dtype=torch.float32), ranks, float(threshold))
    return order[keep.numpy()]


def nms_within_crop(masks: MaskSet, threshold: float = BOX_NMS) -> MaskSet:
    """Step 5: box NMS among the masks of one crop, scored by predicted IoU."""
    return masks.take(box_nms(masks.boxes, masks.predicted_iou, threshold))


def nms_across_crops(masks: MaskSet, threshold: float = CROP_NMS) -> MaskSet:
    """Step 6: box NMS over all crops' masks preferring masks from smaller crops."""
    return masks.take(box_nms(masks.boxes, 1.0 / masks.crop_area, threshold))


def _outside_weights(box, shape, padded_shape, pads) -> np.ndarray:
    """Pixel weights of a box patch padded by one background pixel on the sides where the image
    goes on: 1 inside, 0 on the padding except one pixel per region of the image outside the
    box, which weighs that region's whole area."""
    (height, width), (x0, y0, x1, y1) = shape, box
    top, bottom, left, right = pads
    weight = np.zeros(padded_shape)
    weight[top:padded_shape[0] - bottom, left:padded_shape[1] - right] = 1.0
    # The image minus the box is one connected region, or two strips when the box spans the
    # image's width (or height); a strip's padding row (column) lies at an end of the patch.
    if x0 == 0 and x1 == width - 1:
        if top:
            weight[0, 0] = y0 * width
        if bottom:
            weight[-1, 0] = (height - 1 - y1) * width
    elif y0 == 0 and y1 == height - 1:
        if left:
            weight[0, 0] = x0 * height
        if right:
            weight[0, -1] = (width - 1 - x1) * height
    else:
        weight[0 if top else -1, 0] = height * width - (x1 - x0 + 1) * (y1 - y0 + 1)
    return weight


def remove_small_regions(patch: np.ndarray, box, shape: Tuple[int, int], min_area: int
                         ) -> Tuple[np.ndarray, np.ndarray, bool]:
    """SAM's cleanup of one mask: fill holes, then drop islands, smaller than ``min_area`` pixels
    (8-connected); when every island is small the largest stays.

    Computed on the box patch, padded so that background components reaching past the box get
    their full size in the image (hand-written because scipy labels only the array it is given,
    and labelling whole 1080p images per mask is ~20 ms each).

    Returns
    -------
    patch : bool array, the cleaned mask inside ``box``
    box : (4,) int64, its (possibly smaller) bounding box
    changed : bool
    """
    height, width = shape
    x0, y0, x1, y1 = (int(v) for v in box)
    pads = (int(y0 > 0), int(y1 < height - 1), int(x0 > 0), int(x1 < width - 1))
    top, bottom, left, right = pads
    background = np.pad(~patch, ((top, bottom), (left, right)), constant_values=True)
    labels, count = ndimage.label(background, structure=_EIGHT)
    sizes = np.bincount(labels.ravel(), weights=_outside_weights((x0, y0, x1, y1), shape, background.shape,
                                                                 pads).ravel(), minlength=count + 1)
    holes = np.nonzero(sizes[1:] < min_area)[0] + 1
    changed = len(holes) > 0
    inside = (slice(top, labels.shape[0] - bottom), slice(left, labels.shape[1] - right))
    ring = np.ones(labels.shape, dtype=bool)
    ring[inside] = False
    if changed and np.isin(holes, labels[ring]).any():
        # a "hole" reaching past the box (only in images narrower than min_area): the mask grows
        # beyond its box, so clean it as a whole-image patch
        full = np.zeros(shape, dtype=bool)
        full[y0:y1 + 1, x0:x1 + 1] = patch
        return remove_small_regions(full, (0, 0, width - 1, height - 1), shape, min_area)
    mask = patch | np.isin(labels[inside], holes) if changed else patch

    labels, count = ndimage.label(mask, structure=_EIGHT)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)[1:]
    if np.any(sizes < min_area):
        changed = True
        large = np.nonzero(sizes >= min_area)[0] + 1
        mask = np.isin(labels, large if len(large) else [int(np.argmax(sizes)) + 1])
    ys, xs = np.nonzero(mask)
    new_box = np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max(), y0 + ys.max()], np.int64)
    return mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1], new_box, changed


def clean_small_regions(masks: MaskSet, min_area: int = MIN_REGION_AREA,
                        threshold: float = max(BOX_NMS, CROP_NMS)) -> MaskSet:
    """Step 7: clean every mask (:func:`remove_small_regions`), then box NMS on the new boxes
    with score 1 for unchanged masks and 0 for changed ones."""
    if len(masks) == 0 or min_area <= 0:
        return masks
    cleaned = [remove_small_regions(p, b, masks.shape, min_area) for p, b in zip(masks.patches, masks.boxes)]
    updated = MaskSet(masks.shape, np.stack([c[1] for c in cleaned]), tuple(c[0] for c in cleaned),
                      masks.predicted_iou, masks.stability, masks.crop_area, masks.output)
    unchanged = np.array([not c[2] for c in cleaned], np.float64)
    return updated.take(box_nms(updated.boxes, unchanged, threshold))


# --------------------------------------------------------------------------- LangSplat's second NMS


def second_nms(masks: MaskSet, iou_threshold: float = SECOND_IOU, score_threshold: float = SECOND_SCORE,
               inside: float = NESTED_INSIDE, cover: float = NESTED_COVER) -> MaskSet:
    """LangSplat's mask NMS of one level; the survivors keep their order in ``masks``.

    Score = stability × predicted IoU. A mask is dropped when its IoU with a higher-scoring mask
    exceeds ``iou_threshold`` (whether or not that one is kept), when its score is at most
    ``score_threshold`` (unless no mask passes that test: then the three best pass it), or when
    it is nested: at least ``inside`` of it lies in another mask of which it covers less than
    ``cover``. (LangSplat's overlap-rate form, 1 − (I/Aᵢ)(I/Aⱼ) > 1 − 0.5, always holds for such a
    pair, and its fallback for "every mask nested" cannot trigger: the largest mask is never
    nested.) Pairwise intersections come from one sparse product of the masks' pixels.
    """
    n = len(masks)
    if n == 0:
        return masks
    scores = masks.stability.astype(np.float64) * masks.predicted_iou.astype(np.float64)
    order = np.argsort(-scores, kind="stable")
    pixels = masks.pixel_matrix()[order]
    inter = (pixels @ pixels.T).toarray()
    area = np.diag(inter).copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = inter / (area[:, None] + area[None, :] - inter)
        share = inter / area[:, None]  # share[i, j]: the part of mask i inside mask j
    higher = np.triu(np.ones((n, n), dtype=bool), k=1)  # [i, j]: i scores higher than j
    keep_iou = ~np.any(higher & (iou > iou_threshold), axis=0)
    keep_score = scores[order] > score_threshold
    if not keep_score.any():
        keep_score[:FALLBACK_KEEP] = True
    nested = (share >= inside) & (share.T < cover)
    np.fill_diagonal(nested, False)
    keep_nested = ~nested.any(axis=1)
    kept = order[keep_iou & keep_score & keep_nested]
    return masks.take(np.sort(kept))


# --------------------------------------------------------------------------- maps and global ids


def paint(masks: MaskSet) -> np.ndarray:
    """(H, W) int32 map of a level: −1, then ``map[mask_k] = k`` in order (later masks win)."""
    out = np.full(masks.shape, -1, dtype=np.int32)
    for k, (patch, (x0, y0, x1, y1)) in enumerate(zip(masks.patches, masks.boxes)):
        out[y0:y1 + 1, x0:x1 + 1][patch] = k
    return out


def segment_maps(levels: LevelMasks) -> Tuple[np.ndarray, np.ndarray]:
    """The view's ``_s.npy`` array and each level's first global id.

    Returns
    -------
    segments : (4, H, W) int32
        Levels default, s, m, l; global ids run on from level to level (default from 0, s from
        n_default, ...), −1 where no mask; a level without masks is all −1.
    offsets : (4,) int64
        Global id of each level's mask 0.
    """
    if len(levels) != len(LEVEL_NAMES):
        raise PairGSError(f"expected {len(LEVEL_NAMES)} levels ({'/'.join(LEVEL_NAMES)}), got {len(levels)}")
    counts = np.array([len(level) for level in levels], np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    maps = []
    for level, offset in zip(levels, offsets):
        local = paint(level)
        maps.append(np.where(local >= 0, local + offset, -1).astype(np.int32))
    return np.stack(maps), offsets


def filter_level(per_crop: Sequence[MaskSet], shape: Tuple[int, int], min_area: int = MIN_REGION_AREA) -> MaskSet:
    """Steps 6–7 of one level: merge the masks of every crop (one entry per crop, each already
    NMS'd within its crop), NMS across crops when there are several, clean small regions."""
    merged = MaskSet.concat(per_crop, shape)
    if len(per_crop) > 1:
        merged = nms_across_crops(merged)
    return clean_small_regions(merged, min_area)
