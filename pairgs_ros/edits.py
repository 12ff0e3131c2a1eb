"""Scene edits: Gaussians removed or moved after the model was built, kept in a log beside it.

A robot that picks an object up, or puts it somewhere else, changes the scene; the model need
not be rebuilt for that. An :class:`EditLog` lists the edits in order, each naming Gaussians by
their index in the scene file (so that the log outlives any model of the scene), and
:func:`apply_edits` makes the edited scene and model from the unedited ones:

- ``remove``: the Gaussians leave the scene, and the tree's nodes lose them (a query cannot
  return them, the background no longer holds them). A query is answered on the scene as
  built first (:meth:`~pairgs_ros.answer.LoadedScene.answer`): when that answer claims mostly
  removed Gaussians (:data:`REMOVED_SHARE`), it is answered as removed, the reason naming the
  edit (:meth:`EditLog.removal`), not with a neighbour whose feature merely shared some of
  the object's views. In the edited model, where a second instance of the object is looked
  for, a node that lost more than :data:`STALE_FRACTION` of its Gaussians does not answer;
- ``move``: a rigid motion (scene coordinates) of the Gaussians' centres, rotations and view
  centres (so that their normals keep facing the side they were seen from).

Target completion's nearest node members are found anew in the edited scene, among the members
of the nodes that still answer, and so are its position links (each loose Gaussian that no
remaining relation edge touches, linked to its nearest centres): links kept from the scene as
built would tie moved Gaussians to where they were, and leave a loose Gaussian whose last edge a
removal took unlinked.

The log is JSON (no pickled objects), written atomically to ``<cache_dir>/edits-<tag>.json``,
the tag hashing the scene's folder as the model's file name does; it records how many
Gaussians the scene had, and a log made for another scene is refused. No ROS here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from typing import Optional, Sequence, Tuple

import numpy as np
from scipy.spatial.transform import Rotation

from .cache import SegmentationModel, scene_identity
from .cluster_tree import ClusterTree
from .completion import in_valid_node
from .errors import PairGSError, PathLike
from .io.atomic import atomic_path
from .io.discovery import SceneFiles
from .io.scene import GaussianScene
from .transform import Sim3, rigid_motion

EDITS_FORMAT = "pairgs-edits/1"
#: A node that lost more than this fraction of its Gaussians to removals no longer answers.
STALE_FRACTION = 0.1
#: A query whose answer on the scene as built claims more removed Gaussians than this share is
#: answered as removed.
REMOVED_SHARE = 0.5
KINDS = ("remove", "move")


@dataclass(frozen=True)
class Edit:
    """One edit of the scene.

    Attributes
    ----------
    kind : "remove" or "move"
    indices : (K,) int64 sorted indices of the Gaussians in the scene file
    rotation : (4,) quaternion x, y, z, w of a move (scene coordinates; identity for a removal)
    translation : (3,) translation of a move, in scene units
    what : the query whose target was edited (for the log's reader)
    """

    kind: str
    indices: np.ndarray
    rotation: Tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
    translation: Tuple[float, ...] = (0.0, 0.0, 0.0)
    what: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise PairGSError(f"edit kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        object.__setattr__(self, "indices", np.unique(np.asarray(self.indices, np.int64)))
        rotation, translation = rigid_motion(self.rotation, self.translation)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation", translation)

    def to_dict(self) -> dict:
        out = {"kind": self.kind, "what": self.what, "indices": self.indices.tolist()}
        if self.kind == "move":
            out.update(rotation=list(self.rotation), translation=list(self.translation))
        return out


@dataclass(frozen=True)
class EditLog:
    """The edits of a scene of ``gaussians`` Gaussians, oldest first."""

    gaussians: int
    edits: Tuple[Edit, ...] = field(default_factory=tuple)

    def __post_init__(self):
        for edit in self.edits:
            if len(edit.indices) and (edit.indices[0] < 0 or edit.indices[-1] >= self.gaussians):
                raise PairGSError(f"edit indices must lie in 0..{self.gaussians - 1}")

    def added(self, edit: Edit) -> "EditLog":
        return dataclasses.replace(self, edits=self.edits + (edit,))

    @cached_property
    def removed_by(self) -> np.ndarray:
        """(N,) int64: per Gaussian of the scene file the position in ``edits`` of the removal
        that took it, −1 for those still there."""
        removed_by = np.full(self.gaussians, -1, np.int64)
        for position, edit in enumerate(self.edits):
            if edit.kind == "remove":
                removed_by[edit.indices] = position
        return removed_by

    def removal(self, indices: np.ndarray) -> Optional[str]:
        """Why a selection of the scene as built, ``indices`` (K,) int64 into the scene file, is
        gone: when more than :data:`REMOVED_SHARE` of it was removed, a reason naming the removal
        that took most of it; None otherwise (and for an empty selection)."""
        taken = self.removed_by[indices]
        taken = taken[taken >= 0]
        if not len(indices) or len(taken) <= REMOVED_SHARE * len(indices):
            return None
        position = int(np.bincount(taken).argmax())
        return (f"removed from the scene: {len(taken)} of its {len(indices)} Gaussians went with edit "
                f"{position + 1} (remove {self.edits[position].what!r})")

    @cached_property
    def _summary(self) -> dict:
        moved = np.zeros(self.gaussians, bool)
        for edit in self.edits:
            if edit.kind == "move":
                moved[edit.indices] = True
        removed = self.removed_by >= 0
        return {"edits": len(self.edits), "removed": int(removed.sum()), "moved": int((moved & ~removed).sum())}

    def summary(self) -> dict:
        """``{"edits", "removed", "moved"}``: how many edits, Gaussians removed, Gaussians moved
        (and not removed since)."""
        return dict(self._summary)

    def save(self, path: PathLike) -> None:
        """Write as JSON, atomically."""
        text = json.dumps({"format": EDITS_FORMAT, "gaussians": self.gaussians,
                           "edits": [edit.to_dict() for edit in self.edits]})
        with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as handle:
            handle.write(text)

    @classmethod
    def load(cls, path: PathLike, gaussians: int) -> "EditLog":
        """The log at ``path`` for a scene of ``gaussians`` Gaussians (an empty log when there is
        no file); PairGSError naming the file when it is unreadable or made for another scene."""
        if not os.path.exists(path):
            return cls(gaussians)
        try:
            with open(path, encoding="utf-8") as handle:
                data = json.load(handle)
            if not isinstance(data, dict) or data.get("format") != EDITS_FORMAT:
                raise PairGSError(f"not an edit log of format {EDITS_FORMAT}")
            if data["gaussians"] != gaussians:
                raise PairGSError(f"made for a scene of {data['gaussians']} Gaussians, this one has {gaussians}; "
                                  f"delete it (or reset the edits) to serve the scene unedited")
            edits = tuple(Edit(e["kind"], e["indices"], tuple(e.get("rotation", (0.0, 0.0, 0.0, 1.0))),
                               tuple(e.get("translation", (0.0, 0.0, 0.0))), str(e.get("what", "")))
                          for e in data["edits"])
            return cls(gaussians, edits)
        except PairGSError as exc:
            raise exc.with_path(path) from None
        except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
            raise PairGSError(f"unreadable edit log ({type(exc).__name__}: {exc})", path) from None


def edits_path(cache_dir: str, files: SceneFiles) -> str:
    """Where the edit log of this scene lives in ``cache_dir`` (beside its models)."""
    tag = hashlib.sha256(scene_identity(files).encode()).hexdigest()[:16]
    return os.path.join(cache_dir, f"edits-{tag}.json")


def scene_motion(sim3: Sim3, rotation: Sequence[float], translation: Sequence[float]) -> Tuple[tuple, tuple]:
    """A rigid motion given in the output frame of ``sim3`` (p' = R p + t there) as the motion of
    scene coordinates: (quaternion x, y, z, w, translation in scene units)."""
    rotation, translation = rigid_motion(rotation, translation)
    frame_rotation, motion = Rotation.from_quat(sim3.rotation), Rotation.from_quat(rotation)
    scene_rotation = frame_rotation.inv() * motion * frame_rotation
    origin = np.asarray(sim3.translation)
    shift = frame_rotation.inv().apply(motion.apply(origin) + np.asarray(translation, np.float64) - origin) / sim3.scale
    return tuple(scene_rotation.as_quat().tolist()), tuple(shift.tolist())


def apply_edits(scene: GaussianScene, model: SegmentationModel,
                log: EditLog) -> Tuple[GaussianScene, SegmentationModel, np.ndarray]:
    """The scene and model after ``log``, and ``original`` (N',) int64: the index in ``scene`` of
    each Gaussian left. The tree keeps its nodes (no rebuild); see the module docstring."""
    if log.gaussians != len(scene):
        raise PairGSError(f"the edit log is for {log.gaussians} Gaussians, the scene has {len(scene)}")
    if not log.edits:
        return scene, model, np.arange(len(scene))
    present = np.ones(len(scene), bool)
    means, quats, view_centres = scene.means, scene.quats, model.view_centres
    for edit in log.edits:
        if edit.kind == "remove":
            present[edit.indices] = False
            continue
        if means is scene.means:  # copied once, at the first move
            means, quats, view_centres = means.copy(), quats.copy(), view_centres.copy()
        motion, index = Rotation.from_quat(edit.rotation), edit.indices
        means[index] = motion.apply(means[index]) + edit.translation
        view_centres[index] = motion.apply(view_centres[index]) + edit.translation
        rotated = motion * Rotation.from_quat(quats[index][:, [1, 2, 3, 0]])  # stored as w, x, y, z
        quats[index] = rotated.as_quat()[:, [3, 0, 1, 2]]
    original = np.flatnonzero(present)
    edited = dataclasses.replace(scene, means=means, quats=quats).subset(original)
    tree, kept = _filtered_tree(model.tree, present)
    valid = model.node_valid & (kept >= 1.0 - STALE_FRACTION)
    features = np.where(valid[:, None], model.node_features, 0).astype(model.node_features.dtype)
    completion = None if model.completion is None else model.completion.subset(present, edited,
                                                                                in_valid_node(tree, valid))
    model = dataclasses.replace(model, tree=tree, node_valid=valid, node_features=features,
                                gaussian_weight=model.gaussian_weight[original], view_centres=view_centres[original],
                                completion=completion)
    return edited, model, original


def _filtered_tree(tree: ClusterTree, present: np.ndarray) -> Tuple[ClusterTree, np.ndarray]:
    """The tree over the present points (renumbered), and (M,) the fraction of each node kept
    (0 for a node that had none)."""
    renumber = np.full(tree.n_points, -1, np.int64)
    renumber[present] = np.arange(int(present.sum()))
    members = renumber[tree.member_index]
    kept = members >= 0
    sizes = tree.size()
    owner = np.repeat(np.arange(len(tree)), sizes)
    counts = np.bincount(owner[kept], minlength=len(tree))
    start = np.concatenate([[0], np.cumsum(counts)])
    filtered = ClusterTree(int(present.sum()), tree.parent, tree.level, tree.threshold, start, members[kept],
                           tree.thresholds)
    return filtered, counts / np.maximum(sizes, 1)
