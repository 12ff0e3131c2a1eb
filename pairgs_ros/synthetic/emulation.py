"""SAM and CLIP emulated on the true label maps of one view (:mod:`.tabletop` writes them).

Masks are the true regions with view inconsistency (parts split off in some views, touching
objects merged in others, 1–2 px boundary jitter, small objects missed, pixels with no mask);
a mask's feature is the MiniLM embedding of one of its object's (or part's) captions plus
view-dependent noise. Every rate is an option of :class:`.options.SynthOptions`.
"""

from __future__ import annotations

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


def _imperfect(labels, options: SynthOptions, rng):
    """SAM's flaws on one level's map: boundaries moved, small masks missed, blobs without a mask."""
    from scipy import ndimage

    labels = _jitter(labels, options.jitter_px, rng)
    for value in np.unique(labels):
        if value >= 0 and (labels == value).sum() < options.small_px and rng.uniform() < options.miss_rate:
            labels[labels == value] = NO_LABEL
    if options.no_mask_rate > 0:
        seeds = rng.uniform(size=labels.shape) < options.no_mask_rate / 25.0
        labels[ndimage.binary_dilation(seeds, iterations=2)] = NO_LABEL
    return labels


def emulate_sam(objects, entities, layout: Layout, options: SynthOptions, rng, level_rng):
    """The four SAM levels (default, s, m, l) of one view as entity-tuple maps: each mask is the
    tuple of entities it covers, so that merged masks can get mixed features.

    Every level gets the same flaws (:func:`_imperfect`); those of levels s, m and l are drawn from
    ``level_rng``, so that what they draw never changes the default level (the one PairGS uses).
    """
    has_parts = {e.parent for e in layout.entities if e.parent >= 0}
    part_of = {e.id: e.parent for e in layout.entities if e.parent >= 0}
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
    default = _imperfect(default, options, rng)
    return [default] + [_imperfect(level, options, level_rng) for level in (level_s, level_m, level_l)]


def mask_tables(levels, entities, entity_features, rngs, noise):
    """Global-index segments (4, H, W) and feature rows for the four levels of one view, the
    features of level l drawn from ``rngs[l]``.

    A mask's feature mixes the caption embeddings of the true entities under it (by pixel
    share, those covering at least 10 %), as CLIP on a crop of merged objects would: one
    random caption each, plus view-dependent noise.
    """
    segments = np.full((4,) + levels[0].shape, -1, np.int32)
    rows = []
    for level, (labels, rng) in enumerate(zip(levels, rngs)):
        for value in np.unique(labels):
            if value < 0:
                continue
            region = labels == value
            truth, count = np.unique(entities[region], return_counts=True)
            share = np.where(truth >= 0, count, 0) / max(count[truth >= 0].sum(), 1)
            dim = next(iter(entity_features.values())).shape[1]
            feature = rng.normal(0, noise, dim)
            for entity, weight in zip(truth, share):
                if entity >= 0 and weight >= 0.1:
                    captions = entity_features[int(entity)]
                    feature += weight * captions[rng.integers(len(captions))]
            segments[level][region] = len(rows)
            rows.append(feature / np.linalg.norm(feature))
    return segments, np.array(rows, np.float32).reshape(len(rows), -1)
