"""SAM emulated on the true label maps of one view (:mod:`.tabletop` writes them).

Masks are the true regions with SAM's inconsistency across views: parts split off in some views,
touching objects merged in others, boundaries jittered by 1–2 px, small masks missed, pixels with
no mask; and, where their rates are set (docs/eval/emulation.md), textured objects broken into
fragments, masks leaking over one side into the background or a neighbour, and thin structures
(a handle, a strap) dropped. Every rate is an option of :class:`.options.SynthOptions`.
"""

from __future__ import annotations

from typing import Collection

import numpy as np

from .layout import NO_LABEL, Layout
from .options import SynthOptions


def _jitter(labels, max_px, rng):
    """Move every region's boundary by up to ``max_px`` pixels (grow or shrink at random)."""
    from scipy import ndimage

    out = labels.copy()
    for value in np.unique(labels):
        if value < 0 or max_px <= 0:
            continue
        region = labels == value
        steps = int(rng.integers(1, max_px + 1))
        if rng.uniform() < 0.5:
            out[ndimage.binary_dilation(region, iterations=steps) & (out == labels)] = value
        else:
            out[region & ~ndimage.binary_erosion(region, iterations=steps)] = NO_LABEL
    return out


def _drop_thin(labels, options: SynthOptions, rng):
    """In ``thin_miss_rate`` of the masks, the structures narrower than about 2·``thin_px`` + 1
    pixels (what a morphological opening removes) get no mask."""
    from scipy import ndimage

    for value in np.unique(labels):
        if value >= 0 and rng.uniform() < options.thin_miss_rate:
            region = labels == value
            labels[region & ~ndimage.binary_opening(region, iterations=options.thin_px)] = NO_LABEL
    return labels


def _fragment(labels, textured: Collection[int], options: SynthOptions, rng):
    """In ``fragment_rate`` of the masks of a textured entity, the mask is cut into 2–4
    fragments: each pixel goes to the nearest of as many random seed pixels."""
    next_value = max(int(labels.max()) + 1, 0)
    for value in np.unique(labels):
        if value < 0 or int(value) not in textured or rng.uniform() >= options.fragment_rate:
            continue
        ys, xs = np.nonzero(labels == value)
        seeds = rng.choice(len(ys), size=min(int(rng.integers(2, 5)), len(ys)), replace=False)
        nearest = np.argmin((ys[:, None] - ys[seeds]) ** 2 + (xs[:, None] - xs[seeds]) ** 2, axis=1)
        labels[ys[nearest > 0], xs[nearest > 0]] = next_value + nearest[nearest > 0] - 1
        next_value += len(seeds) - 1
    return labels


def _leak(labels, options: SynthOptions, rng):
    """In ``leak_rate`` of the masks, the mask grows by up to ``leak_px`` pixels over the half of
    its outline that faces a random direction, taking the background or a neighbour there."""
    from scipy import ndimage

    out = labels.copy()
    ys, xs = np.mgrid[0:labels.shape[0], 0:labels.shape[1]]
    for value in np.unique(labels):
        if value < 0 or rng.uniform() >= options.leak_rate:
            continue
        region = labels == value
        angle = rng.uniform(0, 2 * np.pi)
        side = (ys - ys[region].mean()) * np.sin(angle) + (xs - xs[region].mean()) * np.cos(angle) > 0
        grown = ndimage.binary_dilation(region, iterations=int(rng.integers(1, options.leak_px + 1)))
        out[grown & side & ~region] = value
    return out


def _imperfect(labels, options: SynthOptions, rng, textured: Collection[int] = ()):
    """SAM's flaws on one level's map: boundaries moved, thin structures dropped, textured
    objects fragmented, masks leaking, small masks missed, blobs without a mask. A flaw whose
    rate is 0 draws nothing, so scenes made without it stay as they were."""
    from scipy import ndimage

    labels = _jitter(labels, options.jitter_px, rng)
    if options.thin_miss_rate > 0:
        labels = _drop_thin(labels, options, rng)
    if options.fragment_rate > 0:
        labels = _fragment(labels, textured, options, rng)
    if options.leak_rate > 0:
        labels = _leak(labels, options, rng)
    for value in np.unique(labels):
        if value >= 0 and (labels == value).sum() < options.small_px and rng.uniform() < options.miss_rate:
            labels[labels == value] = NO_LABEL
    if options.no_mask_rate > 0:
        seeds = rng.uniform(size=labels.shape) < options.no_mask_rate / 25.0
        labels[ndimage.binary_dilation(seeds, iterations=2)] = NO_LABEL
    return labels


def textured_labels(layout: Layout) -> frozenset:
    """Entity and object ids whose surface carries a texture image (the masks SAM fragments)."""
    parent = {e.id: e.parent for e in layout.entities}
    ids = {piece.entity for piece in layout.pieces if piece.textured}
    return frozenset(ids | {parent[i] for i in ids if parent[i] >= 0})


def emulate_sam(objects, entities, layout: Layout, options: SynthOptions, rng, level_rng):
    """The four SAM levels (default, s, m, l) of one view as entity-tuple maps: each mask is the
    tuple of entities it covers, so that merged masks can get mixed features.

    Every level gets the same flaws (:func:`_imperfect`); those of levels s, m and l are drawn from
    ``level_rng``, so that what they draw never changes the default level (the one PairGS uses).
    """
    has_parts = {e.parent for e in layout.entities if e.parent >= 0}
    part_of = {e.id: e.parent for e in layout.entities if e.parent >= 0}
    textured = textured_labels(layout)
    # level s: parts on their own; m: objects; l: touching objects merged
    level_s, level_m = entities.copy(), objects.copy()
    level_l = objects.copy()
    for a, b in layout.touching:
        a, b = part_of.get(a, a), part_of.get(b, b)
        if a != b:
            level_l[level_l == b] = a
    # default: objects, with parts split off and touching objects merged in some views
    default = objects.copy()
    for obj in has_parts:
        if rng.uniform() < options.part_split_rate:
            default = np.where(objects == obj, entities, default)
    for a, b in layout.touching:
        a, b = part_of.get(a, a), part_of.get(b, b)
        if a != b and rng.uniform() < options.merge_rate:
            default[default == b] = a
    default = _imperfect(default, options, rng, textured)
    return [default] + [_imperfect(level, options, level_rng, textured) for level in (level_s, level_m, level_l)]
