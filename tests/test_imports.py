"""The import rules: the contracts in setup.cfg (import-linter) hold, each fails when broken, and
a cached restart imports neither numba nor torch."""

import configparser
import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import ROOT

#: per contract of setup.cfg, imports that break it: (file, the import, added inside a function)
BREAKS = {
    "rclpy": [("pairgs_ros/query.py", "import rclpy"), ("msg_adapters/pose.py", "from rclpy.node import Node")],
    "tools": [("pairgs_ros/cache.py", "from .synthetic import toy"),
              ("pairgs_ros/io/scene.py", "from ..eval import evaluate"),
              ("pairgs_ros/pipeline.py", "from . import cli"),
              ("msg_adapters/status.py", "from pairgs_ros.ros import node")],
    "synthetic": [("pairgs_ros/synthetic/toy.py", "from ..bench import perf")],
    "restart": [("pairgs_ros/cluster_tree.py", "import numba"),
                ("pairgs_ros/cache.py", "from .tree import tree_dbscan"),
                ("pairgs_ros/query.py", "import torch")],
}


def _lint_imports(folder, *args):
    """``lint-imports`` on the packages and setup.cfg in ``folder``: (exit status, output)."""
    command = shutil.which("lint-imports", path=os.path.dirname(sys.executable)) or shutil.which("lint-imports")
    assert command, "lint-imports is missing: install the dev extra (pip install -e '.[dev]')"
    result = subprocess.run([command, "--no-cache", "--no-logo", *args], cwd=folder, capture_output=True,
                            text=True, env=dict(os.environ, PYTHONPATH=str(folder)), timeout=120)
    return result.returncode, result.stdout + result.stderr


def test_the_import_contracts_are_kept():
    status, output = _lint_imports(ROOT)
    assert status == 0 and "0 broken" in output, output


def test_every_contract_has_imports_that_break_it():
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    prefix = "importlinter:contract:"
    contracts = {name[len(prefix):] for name in config.sections() if name.startswith(prefix)}
    assert contracts == set(BREAKS)


@pytest.mark.parametrize("contract, path, statement",
                         [(contract, *case) for contract, cases in BREAKS.items() for case in cases])
def test_a_contract_fails_when_broken(tmp_path, contract, path, statement):
    for tree in ("pairgs_ros", "msg_adapters"):
        shutil.copytree(ROOT / tree, tmp_path / tree, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "setup.cfg", tmp_path)
    with open(tmp_path / path, "a", encoding="utf-8") as handle:
        handle.write(f"\n\ndef _injected():\n    {statement}  # noqa\n")
    status, output = _lint_imports(tmp_path, "--contract", contract)
    assert status != 0 and "BROKEN" in output and "1 broken" in output, output


def test_a_cached_restart_imports_neither_numba_nor_torch(toy_scene_dir, tmp_path):
    from pairgs_ros.pipeline import build

    folder, _ = toy_scene_dir
    build(folder, cache_dir=str(tmp_path), progress=False)
    # The library's pieces, then the answer path that the node, `pairgs query` and the demo use.
    restart = ("import json, sys\n"
               "from pairgs_ros.encoders import make_encoder\n"
               "from pairgs_ros.pipeline import load_cached\n"
               "from pairgs_ros.query import QueryEngine\n"
               "model = load_cached(sys.argv[1], cache_dir=sys.argv[2])\n"
               "result = QueryEngine(model, make_encoder('minilm')).query('red ball')\n"
               "from pairgs_ros.answer import load_scene\n"
               "scene = load_scene(sys.argv[1], text_encoder='minilm', cache_dir=sys.argv[2], build=False)\n"
               "answer = scene.answer('red ball')\n"
               "loaded = [name for name in ('numba', 'torch') if name in sys.modules]\n"
               "print(json.dumps({'nodes': result.nodes, 'points': len(answer.target_points), 'loaded': loaded}))\n")
    result = subprocess.run([sys.executable, "-c", restart, str(folder), str(tmp_path)], capture_output=True, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.splitlines()[-1])
    assert report["nodes"] and report["points"] > 0 and report["loaded"] == []
