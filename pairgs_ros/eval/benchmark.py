"""What every method of ``pairgs eval`` works on and hands back.

A generated scene with its ground truth (:class:`BenchmarkScene`, read by :func:`load_benchmark`
from a folder ``pairgs synth`` wrote), and a method's answers to its queries
(:class:`Selections`), asked through the library's answer path
(:meth:`~pairgs_ros.answer.LoadedScene.answer`, default settings) by :func:`answer_queries`,
which also records how well the tree's best node would have done.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..errors import PairGSError, PathLike
from ..io.cameras.cameras_json import read_cameras_json
from ..io.discovery import discover
from ..io.jsonfile import read_json
from ..params import PairGSParams
from ..pipeline import SceneInputs, load_inputs
from ..query import QueryEngine


@dataclass
class BenchmarkScene:
    """A generated scene with its ground truth (see :mod:`pairgs_ros.synthetic.tabletop`)."""

    path: str
    inputs: SceneInputs
    entity: np.ndarray           # (N,) entity per Gaussian, −1 noise
    object: np.ndarray           # (N,) object per Gaussian, −1 noise
    noise: np.ndarray            # (N,) bool
    entities: List[Dict]
    queries: List[Dict]
    eval_cameras: list
    eval_maps: List[Dict[str, np.ndarray]]

    def truth(self, query: Dict) -> np.ndarray:
        """(N,) bool: the query's target Gaussians (parts by entity, objects by object)."""
        labels = self.entity if query["kind"] == "part" else self.object
        return np.isin(labels, query["targets"]) & ~self.noise

    def truth_mask(self, query: Dict, view: int) -> np.ndarray:
        key = "entity" if query["kind"] == "part" else "object"
        return np.isin(self.eval_maps[view][key], query["targets"])


def load_benchmark(path: PathLike) -> BenchmarkScene:
    path = os.fspath(path)
    gt = os.path.join(path, "gt")
    if not os.path.isdir(gt):
        raise PairGSError("scene has no gt/ folder (evaluate scenes made by 'pairgs synth')", path)
    try:
        with np.load(os.path.join(gt, "gaussians.npz"), allow_pickle=False) as labels:
            entity, obj, noise = labels["entity"], labels["object"], labels["noise"]
    except (OSError, KeyError, ValueError) as exc:
        raise PairGSError(f"unreadable ground truth ({type(exc).__name__}: {exc})", gt) from None
    entities, queries = read_json(os.path.join(gt, "entities.json")), read_json(os.path.join(path, "queries.json"))
    cameras = read_cameras_json(os.path.join(gt, "eval_cameras.json"))
    maps = []
    for camera in cameras:
        with np.load(os.path.join(gt, f"{camera.name}.npz"), allow_pickle=False) as data:
            maps.append({"object": data["object"], "entity": data["entity"]})
    inputs = load_inputs(discover(path), part_level=PairGSParams().part_feature_level)
    if len(entity) != len(inputs.scene):
        raise PairGSError(f"gt/gaussians.npz labels {len(entity)} Gaussians, the PLY has {len(inputs.scene)}", gt)
    return BenchmarkScene(path, inputs, entity, obj, noise, entities, queries, cameras, maps)


@dataclass
class Selections:
    """One method's answers on one scene, in query order: the selected Gaussians per query
    (``indices``, rendered for the 2D score), the published target (``targets``, the target
    metrics' cloud), the seconds it took, what else it reports per query and per scene, and for
    trees per query the members of the oracle node (the best node by 3D IoU; None where the query
    names nothing), which the evaluation renders like a selection."""

    indices: List[np.ndarray]
    targets: List[np.ndarray]
    seconds: float
    feature_dim: int
    per_query: List[Dict] = field(default_factory=list)
    extra: Dict = field(default_factory=dict)
    oracle_members: List[Optional[np.ndarray]] = field(default_factory=list)


def tree_oracle(tree, truth: np.ndarray, valid: np.ndarray):
    """Per node its 3D IoU with ``truth`` (boundary noise not counted), (M,)."""
    sizes = np.diff(tree.member_start)
    if not len(sizes):
        return np.zeros(0)
    member_truth = truth[tree.member_index].astype(np.int64)
    member_valid = valid[tree.member_index].astype(np.int64)
    starts = tree.member_start[:-1]
    nonempty = sizes > 0
    inter = np.zeros(len(sizes))
    counted = np.zeros(len(sizes))
    inter[nonempty] = np.add.reduceat(member_truth, starts[nonempty])
    counted[nonempty] = np.add.reduceat(member_valid, starts[nonempty])
    union = truth.sum() + counted - inter
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0)


def answer_queries(scene, model, encoder, scores_for_oracle: bool, settings=None
                   ) -> Tuple[List[np.ndarray], List[np.ndarray], List[Dict]]:
    """Every query of ``scene`` through one LoadedScene with ``settings`` (AnswerSettings, the
    defaults when None): selections, published targets, and per query whether it was rejected
    and (for trees) the oracle node's 3D IoU and its rank in the score order."""
    from ..answer import AnswerSettings, LoadedScene

    loaded = LoadedScene(scene.inputs.scene, model, QueryEngine(model, encoder))
    valid = ~scene.noise
    selections, targets, records = [], [], []
    settings = settings or AnswerSettings()
    for query in scene.queries:
        answer = loaded.answer(query["text"], settings)
        result = answer.result
        record = {"rejected": not result.match, "reason": result.reason, "match_score": result.match_score,
                  "no_part_node": result.part_missing,
                  "nodes": result.nodes, "levels": result.levels}
        if scores_for_oracle and query["targets"]:
            ious = tree_oracle(model.tree, scene.truth(query), valid)
            scores = loaded.engine.cosines(query["text"], settings.centred)
            oracle = int(np.argmax(ious)) if len(ious) else -1
            record.update({"oracle_node": oracle, "oracle_iou3d": float(ious[oracle]) if oracle >= 0 else 0.0,
                           "oracle_rank": int((scores > scores[oracle]).sum()) if oracle >= 0 else -1,
                           "oracle_level": int(model.tree.level[oracle]) if oracle >= 0 else -1})
        selections.append(answer.selected)
        targets.append(answer.split.target)
        records.append(record)
    return selections, targets, records
