"""Text queries (PairGS stage Q): requests, node scores and the selection of tree nodes.

A request is plain text or JSON ``{"text", "mode", "min_score"}`` (:func:`parse_request`, shared
by the node and the CLI). Every node of the tree, at any level, is scored against the query;
``best`` returns the highest one, ``plural`` every node within ``margin`` of it that is not nested
in another selected node.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, List, Optional

import numpy as np

from .encoders import TextEncoder, check_encoder
from .errors import PairGSError
from .tree import ClusterTree

if TYPE_CHECKING:
    from .cache import SegmentationModel

MODES = ("best", "plural")
#: LangSplat's canonical negatives for the relevancy score.
CANONICAL_NEGATIVES = ("object", "things", "stuff", "texture")
MAX_QUERY_BYTES = 4096
REQUEST_FIELDS = ("text", "mode", "min_score")


# --------------------------------------------------------------------------- requests


@dataclass(frozen=True)
class QueryRequest:
    """One query: whitespace-normalised ``text``, ``mode`` in MODES, ``min_score`` or None."""

    text: str
    mode: str = "best"
    min_score: Optional[float] = None


def check_query(text) -> str:
    """``text`` with its whitespace normalised; PairGSError when it is not a usable query."""
    if not isinstance(text, str):
        raise PairGSError("query must be a string")
    try:
        size = len(text.encode("utf-8"))
    except UnicodeEncodeError:
        raise PairGSError("query is not valid UTF-8 text") from None
    if size > MAX_QUERY_BYTES:
        raise PairGSError(f"query is longer than {MAX_QUERY_BYTES} bytes")
    text = " ".join(text.split())
    if not text:
        raise PairGSError("query is empty")
    return text


def check_mode(mode) -> str:
    if mode not in MODES:
        raise PairGSError(f"unknown query mode {mode!r}; choose one of {', '.join(MODES)}")
    return mode


def check_min_score(value, name: str = "min_score") -> Optional[float]:
    """A finite number (bools are not numbers here), or None."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PairGSError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def parse_request(raw, mode: str = "best", min_score: Optional[float] = None) -> QueryRequest:
    """Parse a query as sent: plain text, or a JSON object ``{"text", "mode", "min_score"}``.

    ``mode`` and ``min_score`` are the defaults a JSON request may override. Raises PairGSError
    with a one-line reason for anything else (not text, too long, invalid JSON, unknown field,
    wrong type, NaN).
    """
    text = check_query(raw)  # type, encoding and length of the whole request
    if text.startswith("{"):
        try:
            request = json.loads(raw, parse_constant=_reject_constant)
        except RecursionError:
            raise PairGSError("query JSON is nested too deeply") from None
        except json.JSONDecodeError as exc:
            raise PairGSError(f"query is not valid JSON ({exc.msg} at character {exc.pos})") from None
        if not isinstance(request, dict) or not isinstance(request.get("text"), str):
            raise PairGSError('JSON query needs a "text" string')
        unknown = sorted(set(request) - set(REQUEST_FIELDS))
        if unknown:
            raise PairGSError(f"unknown JSON query field(s): {', '.join(unknown)}")
        text = check_query(request["text"])
        mode = request.get("mode", mode)
        if "min_score" in request:
            min_score = check_min_score(request["min_score"])
    return QueryRequest(text=text, mode=check_mode(mode), min_score=check_min_score(min_score))


def _reject_constant(name: str):
    raise PairGSError(f"query JSON holds {name}, which is not a number")


# --------------------------------------------------------------------------- selection


@dataclass(frozen=True)
class Candidate:
    node: int
    level: int
    score: float
    size: int


@dataclass(frozen=True)
class QueryResult:
    """What a query selected.

    Attributes
    ----------
    text, mode : str
    nodes, levels, scores : the selected node(s), best first
    indices : (K,) int64 sorted Gaussian indices of the selection (the union of its nodes)
    alternatives : the top-5 nodes by score, selected or not
    """

    text: str
    mode: str
    nodes: List[int]
    levels: List[int]
    scores: List[float]
    indices: np.ndarray
    alternatives: List[Candidate] = field(default_factory=list)

    @property
    def score(self) -> float:
        return self.scores[0] if self.scores else float("nan")

    def to_dict(self) -> dict:
        return {"text": self.text, "mode": self.mode, "nodes": self.nodes, "levels": self.levels,
                "scores": self.scores, "points": int(len(self.indices)),
                "alternatives": [c.__dict__ for c in self.alternatives]}


def score_nodes(features: np.ndarray, valid: np.ndarray, text: np.ndarray,
                negatives: Optional[np.ndarray] = None) -> np.ndarray:
    """(M,) scores: cosine with the text, or LangSplat relevancy against ``negatives`` (n, D):
    min over negatives of softmax(10·[cos_pos, cos_neg])₀. Invalid nodes score −inf."""
    cos = features @ text
    if negatives is not None:
        cos_neg = features @ negatives.T
        cos = np.min(1.0 / (1.0 + np.exp(10.0 * (cos_neg - cos[:, None]))), axis=1)
    return np.where(valid, cos, -np.inf).astype(np.float64)


def _promote(tree: ClusterTree, scores: np.ndarray, node: int, tolerance: float) -> int:
    """The highest ancestor of ``node`` scoring within ``tolerance`` of it (``node`` itself if none).

    A cluster carried down the tree sheds a few boundary Gaussians per level, so a chain of
    near-copies scores almost alike and the deepest would win by noise alone; a real part
    (the strap of a camera) scores clearly apart from its parent and stays selected.
    """
    best = node
    for ancestor in tree.ancestors(node):
        if scores[ancestor] >= scores[node] - tolerance:
            best = ancestor
    return best


def select(tree: ClusterTree, scores: np.ndarray, text: str, mode: str = "best", margin: float = 0.05,
           min_score: Optional[float] = None, top: int = 5, ancestor_tolerance: float = 0.01) -> QueryResult:
    """Pick node(s) from ``scores`` (M,); an empty selection when nothing reaches ``min_score``.

    ``best``: the highest-scoring node, promoted to its highest ancestor within
    ``ancestor_tolerance`` (0 disables that). ``plural``: also every further node within
    ``margin`` of the best that is not nested with one already chosen, promoted alike.
    """
    check_mode(mode)
    order = np.argsort(-scores, kind="stable")
    order = order[np.isfinite(scores[order])]
    alternatives = [Candidate(int(n), int(tree.level[n]), float(scores[n]), tree.size(int(n))) for n in order[:top]]
    if not len(order) or (min_score is not None and scores[order[0]] < min_score):
        return QueryResult(text, mode, [], [], [], np.zeros(0, np.int64), alternatives)
    chosen = [_promote(tree, scores, int(order[0]), ancestor_tolerance)]
    if mode == "plural":
        floor = scores[order[0]] - margin
        for node in order[1:]:
            if scores[node] < floor:
                break
            node = _promote(tree, scores, int(node), ancestor_tolerance)
            if not any(tree.nested(node, c) for c in chosen):
                chosen.append(node)
    selected = np.zeros(tree.n_points, bool)  # a mask, not np.unique: O(N) instead of sorting K
    for node in chosen:
        selected[tree.members(node)] = True
    indices = np.flatnonzero(selected)
    return QueryResult(text, mode, chosen, [int(tree.level[n]) for n in chosen],
                       [float(scores[n]) for n in chosen], indices, alternatives)


class QueryEngine:
    """Answers text queries on a model with one encoder (the canonical negatives are encoded once)."""

    def __init__(self, model: SegmentationModel, encoder: TextEncoder):
        check_encoder(encoder, model.encoder, model.node_features.shape[1] if len(model.node_features)
                      else encoder.dim)
        self.model = model
        self.encoder = encoder
        self._negatives = None

    def query(self, text: str, mode: str = "best", min_score: Optional[float] = None, relevancy: bool = False,
              margin: float = 0.05) -> QueryResult:
        text = check_query(text)
        embedding = self.encoder.encode([text])[0]
        negatives = None
        if relevancy:
            if self._negatives is None:
                self._negatives = self.encoder.encode(list(CANONICAL_NEGATIVES))
            negatives = self._negatives
        scores = score_nodes(self.model.node_features, self.model.node_valid, embedding, negatives)
        return select(self.model.tree, scores, text, mode=mode, margin=margin, min_score=min_score)
