"""A bad-input case's sandbox: a fresh copy of the fuzz scene, its model, its files."""

import json
import shutil
from functools import cached_property
from pathlib import Path
from typing import List

from pairgs_ros.cache import cache_path, default_cache_dir
from pairgs_ros.io.discovery import discover
from pairgs_ros.params import PairGSParams

PLY = "point_cloud/iteration_0/point_cloud.ply"
FEATURES = "language_features"
DEEP = "[" * 100_000  # beyond any JSON parser's recursion limit


class Work:
    """One case's sandbox: a fresh copy of the fuzz scene (made on first use) and its model."""

    def __init__(self, fuzz_scene, tmp_path: Path, monkeypatch):
        self.source, self.model_bytes = fuzz_scene
        self.tmp, self.monkeypatch = tmp_path, monkeypatch

    @cached_property
    def scene(self) -> Path:
        shutil.copytree(self.source, self.tmp / "scene", ignore=shutil.ignore_patterns(".pairgs_cache"))
        return self.tmp / "scene"

    def model(self) -> Path:
        """The built model, where this copy's default cache folder expects it."""
        files = discover(self.scene)
        path = Path(cache_path(default_cache_dir(files), files, PairGSParams()))
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(self.model_bytes)
        return path

    def views(self, suffix: str) -> List[Path]:
        return sorted((self.scene / FEATURES).glob(f"*{suffix}"))

    def cameras(self) -> list:
        return json.loads((self.scene / "cameras.json").read_text())

    def write(self, relative: str, text: str) -> Path:
        path = self.scene / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        return path
