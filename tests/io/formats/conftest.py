"""PlayCanvas splat-transform, an independent implementation of every format, as an oracle:
its CLI, and train-1000.ply written by it in each format it writes."""

import json
import os
import pathlib
import shutil
import subprocess

import pytest
from conftest import REAL_DATA

from pairgs_ros.io.scene import read_ply

#: where tests look for splat-transform: $PAIRGS_SPLAT_TRANSFORM (its CLI), else this npm prefix
SPLAT_TRANSFORM_PREFIX = pathlib.Path.home() / ".cache" / "pairgs_ros" / "splat-transform"


@pytest.fixture(scope="session")
def splat_transform():
    """(run(args), version) of the splat-transform CLI; skips when node or the package is absent."""
    cli = os.environ.get("PAIRGS_SPLAT_TRANSFORM") or str(SPLAT_TRANSFORM_PREFIX / "node_modules" / ".bin"
                                                           / "splat-transform")
    if shutil.which("node") is None or not os.path.isfile(cli):
        pytest.skip("splat-transform (npm @playcanvas/splat-transform) is not installed")
    package = pathlib.Path(os.path.realpath(cli)).parent.parent / "package.json"
    version = tuple(int(v) for v in json.loads(package.read_text())["version"].split(".")[:2])

    def run(*args):
        result = subprocess.run([cli, "-q", "-w", *map(str, args)], capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
    return run, version


@pytest.fixture(scope="session")
def oracle_files(splat_transform, tmp_path_factory):
    """(train-1000.ply (SH degree 3), {kind: file splat-transform wrote}, its version)."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"{REAL_DATA} is absent")
    run, version = splat_transform
    folder = tmp_path_factory.mktemp("oracle")
    source = REAL_DATA / "train-1000.ply"
    (folder / "sog").mkdir()
    outputs = {"compressed": folder / "t.compressed.ply", "spz4": folder / "t.spz", "sog": folder / "t.sog",
               "sog_folder": folder / "sog" / "meta.json"}
    for key, out in outputs.items():
        run(source, out, *(["-g", "cpu"] if key.startswith("sog") else []))
    outputs["spz3"] = folder / "t3.spz"
    run(source, outputs["spz3"], "--spz-version", "3")
    return read_ply(source), outputs, version
