"""The scene follows the robot: ``~/remove_target``, ``~/move_target`` and ``~/reset_edits``.

Each edit is made on the last answer's selection (every Gaussian of the nodes it selected, not
only the points the target options kept: the object is picked up whole), added to the served
scene's edit log (:mod:`pairgs_ros.edits`), saved beside the model before it is served, and
served from the next query on. The stale answer's clouds are then replaced by every output's
empty message and a notice on ``~/status`` says what changed. Edits wait for the answer under
way (the answering lock), so that no answer mixes two scenes.
"""

from __future__ import annotations

import os
from typing import Callable, Optional, Tuple

import numpy as np
from std_msgs.msg import Header

from ..edits import Edit, EditLog, scene_motion
from ..errors import PairGSError
from .answering import Answering


class SceneEditor:
    """The edits of a node's served scene.

    Parameters
    ----------
    answering : the node's Answering (its lock, last target, publishers and mailbox)
    settings : callable() -> QuerySettings (the frame and the sim(3) of the clouds)
    now : callable() -> builtin_interfaces/Time
    prepare : callable(LoadedScene) -> LoadedScene, what the node computes ahead of queries
    """

    def __init__(self, answering: Answering, settings: Callable, now: Callable, prepare: Callable):
        self._answering, self._settings, self._now, self._prepare = answering, settings, now, prepare

    def remove_target(self) -> Tuple[bool, str]:
        """The last target leaves the scene."""
        return self._edit(lambda target: Edit("remove", target[1], what=target[0]))

    def move_target(self, frame_id: str, rotation, translation) -> Tuple[bool, str]:
        """The last target moved by a rigid motion given in ``frame_id`` (the clouds' frame, or
        empty for it): p' = R p + t."""
        settings = self._settings()
        if frame_id not in ("", settings.frame_id):
            return False, (f"move_target is in frame {frame_id!r}; give it in {settings.frame_id!r}, the frame of "
                           f"the clouds (tf2 can transform it there)")

        def move(target):
            scene_rotation, scene_translation = scene_motion(settings.answer.sim3, rotation, translation)
            return Edit("move", target[1], scene_rotation, scene_translation, what=target[0])

        return self._edit(move)

    def reset(self) -> Tuple[bool, str]:
        """Every edit undone: the scene as built, and no edit log."""
        with self._answering.lock:
            loaded = self._loaded()
            if isinstance(loaded, str):
                return False, loaded
            if loaded.edits_path is not None and os.path.exists(loaded.edits_path):
                os.remove(loaded.edits_path)
            self._serve(loaded.with_edits(EditLog(loaded.edits.gaussians)), "reset", "")
            return True, "edits undone: the scene is served as it was built"

    def _loaded(self):
        """The served scene, or why it cannot be edited now."""
        reason = self._answering.status.refusal()
        loaded = self._answering.status.state.loaded
        if reason is not None:
            return reason
        if loaded.edits_path is None:
            return "this scene has no place to keep edits"
        return loaded

    def _edit(self, make: Callable) -> Tuple[bool, str]:
        """``make(last target)`` -> the Edit, added, saved and served."""
        with self._answering.lock:
            loaded = self._loaded()
            if isinstance(loaded, str):
                return False, loaded
            target: Optional[Tuple[str, np.ndarray]] = self._answering.last_target
            if target is None or not len(target[1]):
                return False, "no target to edit: ask for one first (the last answer selected nothing)"
            try:
                edit = make(target)
                edits = loaded.edits.added(edit)
                edits.save(loaded.edits_path)
            except PairGSError as exc:
                return False, str(exc)
            self._serve(loaded.with_edits(edits), edit.kind, edit.what)
            if edit.kind == "remove":
                self._answering.last_target = None
            done = "removed from" if edit.kind == "remove" else "moved in"
            return True, f"{len(edit.indices)} Gaussians of {edit.what!r} {done} the scene"

    def _serve(self, loaded, kind: str, what: str) -> None:
        """Serve ``loaded`` now; the stale answer's clouds are replaced by empty ones."""
        answering = self._answering
        answering.status.update(loaded=self._prepare(loaded))
        if kind == "reset":
            answering.last_target = None
        header = Header(frame_id=self._settings().frame_id, stamp=self._now())
        answering.publish_empty(header)
        answering.mailbox.record({"edit": kind, "what": what, **loaded.edits.summary(), "points": 0,
                                  "stamp": [header.stamp.sec, header.stamp.nanosec]})
