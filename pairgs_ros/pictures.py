"""Pictures for people: an image with a caption under it, and a view's SAM masks at their four
levels side by side (``pairgs masks``; ``pairgs query --png`` captions its overlay)."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .io.features import LEVEL_NAMES

#: mask colours, picked by mask id: neighbouring ids get unrelated colours
PALETTE = np.random.default_rng(0).uniform(0.2, 1.0, (997, 3)).astype(np.float32)
#: how much of a mask's colour covers the image under it
MASK_STRENGTH = 0.6
CAPTION_HEIGHT = 18


def _as_uint8(image: np.ndarray) -> np.ndarray:
    array = np.asarray(image)
    return array if array.dtype == np.uint8 else np.clip(np.round(array * 255), 0, 255).astype(np.uint8)


def with_caption(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with a strip under it holding ``text`` (cut to the width, ending in "…").

    Parameters
    ----------
    image : (H, W, 3) uint8, or float in [0, 1]
    text : str

    Returns
    -------
    captioned : (H + 18, W, 3) uint8
    """
    from PIL import Image, ImageDraw, ImageFont

    pixels = _as_uint8(image)
    height, width = pixels.shape[:2]
    canvas = Image.new("RGB", (width, height + CAPTION_HEIGHT), (20, 20, 20))
    canvas.paste(Image.fromarray(pixels), (0, 0))
    draw, font = ImageDraw.Draw(canvas), ImageFont.load_default()
    shown = text
    while shown and draw.textlength(shown, font=font) > width - 6:
        shown = shown[:-1]
    if shown != text:
        shown = shown[:-1] + "…" if len(shown) > 1 else ""
    draw.text((3, height + 3), shown, fill=(235, 235, 235), font=font)
    return np.asarray(canvas)


def mask_sheet(segments: np.ndarray, image: Optional[np.ndarray] = None,
               names: Sequence[str] = LEVEL_NAMES) -> np.ndarray:
    """A view's mask maps drawn two by two, each mask in a colour of its own over ``image``,
    each captioned with its level's name and mask count.

    Parameters
    ----------
    segments : (L, H, W) int
        Per level, the mask id of each pixel (−1: no mask), as ``<view>_s.npy`` holds them.
    image : (H, W, 3) float in [0, 1], optional
        The view's picture under the masks; dark grey when None.
    names : sequence of str
        The levels' names.

    Returns
    -------
    sheet : (2 (H + 18), 2 W, 3) uint8
        Levels left to right, top to bottom (for L = 4).
    """
    ids = np.asarray(segments).astype(np.int64)
    height, width = ids.shape[1:]
    under = np.full((height, width, 3), 0.15, np.float32) if image is None else np.asarray(image, np.float32)
    tiles = []
    for level, name in zip(ids, names):
        covered = level >= 0
        colours = PALETTE[np.where(covered, level, 0) % len(PALETTE)]
        tile = np.where(covered[..., None], (1 - MASK_STRENGTH) * under + MASK_STRENGTH * colours, under)
        count = len(np.unique(level[covered]))
        tiles.append(with_caption(tile, f"{name}: {count} masks, {covered.mean():.0%} covered"))
    rows = [np.concatenate(tiles[k:k + 2] + [np.zeros_like(tiles[0])] * (2 - len(tiles[k:k + 2])), axis=1)
            for k in range(0, len(tiles), 2)]
    return np.concatenate(rows, axis=0)
