"""How a tree node scores against a text (PairGS stage Q): its feature centred on the scene's
mean, cosines, LangSplat's relevancy, the absent-object rule on the best node, and how a node
below an object scores as the part a compound phrase names.

Split from :mod:`.query` (requests and selection), which reads these scores.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .cluster_tree import ClusterTree
from .errors import PairGSError


def centred_features(features: np.ndarray, valid: np.ndarray, tree: ClusterTree,
                     mean: Optional[np.ndarray] = None) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """(M, D) float32 node ``features`` (M, D) less the scene's mean over the ``valid`` (M,) nodes of
    ``tree`` (or the given ``mean`` (D,): an edited scene keeps its built scene's, so that their
    scores compare), L2-normalised, zeros where invalid, and that mean (None, features unchanged,
    with fewer than two valid nodes). A node weighs its members' mean share of the valid nodes
    holding them: an object copied down the levels counts once.

    CLIP's image embeddings share a large component (the modality gap's cone, and what every
    image matches a little of every text through): a node's cosine with a text is mostly that
    part, scaled by how much of its feature the part is, which differs from node to node (a
    node averaged over fewer views keeps more noise, a salient neighbour's share tilts it), so
    the right node may rank below another and the absent-object rule reads the part, not the
    match. The scene's mean node feature is that common part as this scene holds it; what is
    left is what sets one node apart from the others (docs/method.md, Q).
    """
    out = np.zeros(features.shape, np.float32)
    if mean is None and int(np.count_nonzero(valid)) >= 2:
        node = np.repeat(np.arange(len(tree)), np.diff(tree.member_start))
        members, node = tree.member_index[valid[node]], node[valid[node]]
        share = np.bincount(node, 1.0 / np.bincount(members, minlength=tree.n_points)[members], minlength=len(tree))
        weight = (share / np.maximum(np.diff(tree.member_start), 1))[valid]
        mean = ((weight @ features[valid]) / max(weight.sum(), 1e-12)).astype(np.float32)
    if mean is None:
        out[valid] = features[valid]
        return out, None
    rest = features[valid] - mean
    out[valid] = rest / np.maximum(np.linalg.norm(rest, axis=1, keepdims=True), 1e-12)
    return out, mean


def relevancy(features: np.ndarray, text: np.ndarray, negatives: np.ndarray) -> np.ndarray:
    """LangSplat relevancy of (M, D) features: min over the negatives (n, D) of
    softmax(10·[cos(f, text), cos(f, negative)])₀, (M,)."""
    cos = features @ text
    return np.min(1.0 / (1.0 + np.exp(10.0 * (features @ negatives.T - cos[:, None]))), axis=1)


def score_nodes(features: np.ndarray, valid: np.ndarray, text: np.ndarray,
                negatives: Optional[np.ndarray] = None) -> np.ndarray:
    """(M,) scores: cosine with the text, or :func:`relevancy` against ``negatives`` (n, D) when
    given. Invalid nodes score −inf."""
    scores = features @ text if negatives is None else relevancy(features, text, negatives)
    return np.where(valid, scores, -np.inf).astype(np.float64)


def part_scores(features: np.ndarray, valid: np.ndarray, tree: ClusterTree, whole: int, phrase: np.ndarray,
                modifier: np.ndarray) -> np.ndarray:
    """(M,) for each node nested below ``whole`` with a feature, the cosine of its row of
    ``features`` less ``whole``'s row with the ``phrase`` embedding less the ``modifier``'s (each
    difference L2-normalised); −inf for every other node. ``features`` (M, D) are the rows the
    query scores: :func:`centred_features` (each node less the scene's mean, re-normalised), or
    the features as built; ``valid`` (M,), ``phrase`` and ``modifier`` (D,).

    A part is what sets a child apart from its object ("head" of "duck head" is what the duck's
    head node holds beside the duck), so its reference is the object's own row, not the scene's
    mean alone: centred on the scene, a small part's node keeps more of its few views' noise
    than its object's and scores below it for the phrase itself (docs/method.md, Q).
    """
    below = tree.descendants(whole) & valid
    scores = np.full(len(tree), -np.inf)
    if not below.any():
        return scores
    rest = features[below] - features[whole]
    direction = phrase - modifier
    rest /= np.maximum(np.linalg.norm(rest, axis=1, keepdims=True), 1e-12)
    scores[below] = rest @ (direction / max(float(np.linalg.norm(direction)), 1e-12))
    return scores


def absent_check(feature: np.ndarray, text: np.ndarray, negatives: Optional[np.ndarray],
                 rule) -> Tuple[float, Optional[str]]:
    """(the value ``rule`` tests, why the node ``feature`` (D,) does not match ``text`` or None when
    it does); ``rule`` is a TextEncoder's ``absent_rule``; ``negatives`` (n, D) only for relevancy."""
    kind, threshold = rule
    if kind == "cosine":
        value = float(feature @ text)
    elif kind == "relevancy":
        value = float(relevancy(feature[None], text, negatives)[0])
    else:
        raise PairGSError(f"unknown absent rule {kind!r}; use cosine or relevancy")
    return value, None if value >= threshold else f"no match: {kind} {value:.3f} of the best node < {threshold:g}"
