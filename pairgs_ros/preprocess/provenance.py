"""Which run wrote each view of a ``language_features/`` folder, so that no two kinds of features mix.

``meta.json`` records, besides the encoder and the settings of the latest run (``preprocess``):

- ``runs``: run id -> ``{"encoder", "preprocess"}``, the settings of every run that wrote a view
  still there (the id hashes them, checkpoint contents included);
- ``views``: stem -> the id of the run that wrote it, recorded after its files;
- ``provenance``: the id of the latest run;
- ``checkpoints``: the checkpoints' content hashes with the stat they were taken at, so that a
  rerun hashes an unchanged checkpoint file only once.

A resumed run (with or without ``--overwrite``) redoes exactly the views another run wrote, and a
build refuses a folder whose views were not all written by the run ``meta.json`` names
(:func:`pairgs_ros.io.features.check_view_runs`).
"""

from __future__ import annotations

import hashlib
import json
from typing import Dict, Iterable, List, Mapping, Optional

from ..cache import file_hashes
from ..io.features import write_meta

__all__ = ["run_id", "checkpoint_hashes", "view_runs", "differing", "MetaRecord"]


def run_id(settings: Mapping) -> str:
    """A short hash of a run's ``{"encoder", "preprocess"}`` settings."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def checkpoint_hashes(paths: Iterable[Optional[str]], meta: Mapping) -> Dict[str, dict]:
    """The content hashes of the checkpoint files given (None skipped), reusing ``meta``'s kept ones."""
    return file_hashes([path for path in paths if path], meta.get("checkpoints"))


def view_runs(meta: Mapping, stems: Iterable[str]) -> Dict[str, Optional[str]]:
    """Per finished view, the id of the run that wrote it: its ``views`` entry; for a folder an
    earlier version wrote (no ``views``), the id of its settings; None when no pairgs preprocess
    wrote it. Views whose files are there but are not recorded (a run stopped between the two)
    are left out: they are redone."""
    views = meta.get("views")
    if isinstance(views, dict):
        return {stem: views[stem] for stem in stems if isinstance(views.get(stem), str)}
    legacy = run_id({"encoder": meta.get("encoder"), "preprocess": meta["preprocess"]}) if "preprocess" in meta \
        else None
    return {stem: legacy for stem in stems}


def differing(meta: Mapping, run: Optional[str], expected: Mapping) -> List[str]:
    """Which of ``encoder`` and ``preprocess`` the run ``run`` made differently than ``expected``."""
    settings = meta.get("runs", {}).get(run) if isinstance(meta.get("runs"), dict) else None
    if settings is None and "preprocess" in meta and "runs" not in meta:
        settings = meta
    if not isinstance(settings, dict):
        return list(expected)
    return [key for key in expected if settings.get(key) != expected[key]]


class MetaRecord:
    """``meta.json`` kept up to date as views are written (each write atomic)."""

    def __init__(self, folder: str, expected: Mapping, dim: int, runs: Mapping[str, Optional[str]],
                 old_meta: Mapping, checkpoints: Mapping[str, dict]):
        self.folder, self.expected, self.dim = folder, dict(expected), dim
        self.current = run_id(expected)
        known = old_meta.get("runs") if isinstance(old_meta.get("runs"), dict) else {}
        self.views = {stem: run for stem, run in runs.items() if run is not None}
        self.runs = {run: known.get(run, {}) for run in set(self.views.values())}
        self.runs[self.current] = {key: expected[key] for key in ("encoder", "preprocess")}
        self.checkpoints = dict(checkpoints)

    def write(self) -> None:
        self.runs = {run: settings for run, settings in self.runs.items()
                     if run == self.current or run in self.views.values()}
        write_meta(self.folder, self.expected["encoder"], self.dim, preprocess=self.expected["preprocess"],
                   provenance=self.current, runs=self.runs, views=dict(sorted(self.views.items())),
                   checkpoints=self.checkpoints)

    def finished(self, stem: str) -> None:
        """Record ``stem`` as written by this run (after its files)."""
        self.views[stem] = self.current
        self.write()
