"""CLIP emulated for the masks of one view: a mask's feature in the query encoder's space.

A mask's feature mixes the caption embeddings of the true entities under it by pixel share (those
covering at least 10 %), one random caption each, plus view-dependent noise, as CLIP on a crop of
merged objects. Where the options set them (docs/eval/emulation.md), it also has CLIP's traits:
its cosine scale (a small content term beside the direction all texts share and a constant
image-side offset, the modality gap), a part seen as its object, colours barely told apart, and
the larger entity of a crop outweighing its pixel share.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np

from .layout import Layout
from .options import SynthOptions

#: colour words a caption loses in its colourless embedding (CLIP tells colours apart weakly)
COLOURS = ("white", "yellow", "brown", "black", "grey", "gray", "red", "blue", "green")
_COLOUR = re.compile(r"(?:\b(?:" + "|".join(COLOURS) + r")\b\s*(?:and\s+)?)+")


@dataclass(frozen=True)
class CaptionSpace:
    """What a mask's feature is made of.

    Attributes
    ----------
    captions : dict entity id -> (C, D) caption embeddings (mixed with their colourless ones)
    parent : dict part id -> its object's id
    shared : (D,) unit direction all caption embeddings share (their normalised mean), or None
    gap : (D,) unit image-side offset (a fixed random direction), or None
    """

    captions: Dict[int, np.ndarray]
    parent: Dict[int, int]
    shared: Optional[np.ndarray] = None
    gap: Optional[np.ndarray] = None

    @property
    def dim(self) -> int:
        return next(iter(self.captions.values())).shape[1]


def caption_space(layout: Layout, encoder, options: SynthOptions) -> CaptionSpace:
    """The caption embeddings of every entity of ``layout`` and the directions of CLIP's scale."""
    captions = {e.id: encoder.encode(list(e.captions)) for e in layout.entities}
    if options.colour_confusion > 0:
        for e in layout.entities:
            plain = encoder.encode([_COLOUR.sub("", text).strip() or text for text in e.captions])
            mixed = (1 - options.colour_confusion) * captions[e.id] + options.colour_confusion * plain
            captions[e.id] = (mixed / np.linalg.norm(mixed, axis=1, keepdims=True)).astype(np.float32)
    everything = np.concatenate(list(captions.values()))
    shared = everything.mean(0) / np.linalg.norm(everything.mean(0)) if options.clip_shared > 0 else None
    gap = None
    if options.clip_gap > 0:
        gap = np.random.default_rng(0).normal(size=everything.shape[1])  # one direction for every scene
        gap /= np.linalg.norm(gap)
    return CaptionSpace(captions, {e.id: e.parent for e in layout.entities if e.parent >= 0}, shared, gap)


def mask_feature(truth, count, space: CaptionSpace, options: SynthOptions, rng) -> np.ndarray:
    """(D,) unit feature of one mask over ``count`` pixels of each entity in ``truth`` (−1: none)."""
    share = np.where(truth >= 0, count, 0) / max(count[truth >= 0].sum(), 1)
    weight = share
    if options.salience_power != 1:
        weight = np.where(share >= 0.1, share, 0) ** options.salience_power
        weight = weight / max(weight.sum(), 1e-12)
    feature = rng.normal(0, options.feature_noise, space.dim)
    for entity, pixel_share, w in zip(truth, share, weight):
        if entity >= 0 and pixel_share >= 0.1:
            captions = space.captions[int(entity)]
            content = captions[rng.integers(len(captions))]
            if options.part_confusion > 0 and int(entity) in space.parent:
                whole = space.captions[space.parent[int(entity)]]
                content = (1 - options.part_confusion) * content \
                    + options.part_confusion * whole[rng.integers(len(whole))]
            feature += (options.clip_content * w) * content
    if space.shared is not None:
        feature += options.clip_shared * space.shared
    if space.gap is not None:
        feature += options.clip_gap * space.gap
    return feature / np.linalg.norm(feature)


def mask_tables(levels, entities, space: CaptionSpace, rngs, options: SynthOptions):
    """Global-index segments (4, H, W) and feature rows for the four levels of one view, the
    features of level l drawn from ``rngs[l]`` (:func:`mask_feature`)."""
    segments = np.full((4,) + levels[0].shape, -1, np.int32)
    rows = []
    for level, (labels, rng) in enumerate(zip(levels, rngs)):
        for value in np.unique(labels):
            if value < 0:
                continue
            region = labels == value
            truth, count = np.unique(entities[region], return_counts=True)
            segments[level][region] = len(rows)
            rows.append(mask_feature(truth, count, space, options, rng))
    return segments, np.array(rows, np.float32).reshape(len(rows), -1)
