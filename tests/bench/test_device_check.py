"""scripts/device-check: the dry run's carry list, size and steps, the 64 MiB limit, and a whole
run with no network at all (``unshare -n``), as the lent machine has none."""

import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import REAL_DATA, ROOT

SCRIPT = ROOT / "scripts" / "device-check"


def _run(*args, timeout=60, **env):
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env={**os.environ, **env})


def test_dry_run_prints_the_carry_list_its_size_and_every_step(tmp_path):
    assert os.access(SCRIPT, os.X_OK)
    result = _run("--dry-run", DIR=str(tmp_path / "carried"), OUT=str(tmp_path / "out"))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == f'carry: ["{tmp_path / "carried"}"]'
    assert lines[1].startswith("size: tree ") and lines[1].endswith("(limit 64 MiB)")
    assert "not prepared" in lines[2]
    steps = [line for line in lines if line.startswith("+ ")]
    assert len(steps) == 6, steps
    for step, words in zip(steps, (("pip install", "--no-index", "--no-deps", "--target"),
                                   ("torch.cuda.is_available()",),
                                   ("pytest", "-m cuda", "tests/test_cuda.py"),
                                   ("real-scale --gaussians", "donut_fused.ply", "--size 1000000", "--device cuda"),
                                   ("real-scale --gaussians", "--size 2500000", "--device cuda"),
                                   ("compare", "--table"))):
        for word in words:
            assert word in step, (word, step)
    assert not (tmp_path / "out").exists()  # a dry run writes nothing


def test_dry_run_refuses_a_carry_over_64_mib(tmp_path):
    carried = tmp_path / "carried"
    carried.mkdir()
    with open(carried / "big.bin", "wb") as handle:
        handle.truncate(64 * 1024 * 1024)  # with the tree, over the limit
    result = _run("--dry-run", DIR=str(carried))
    assert result.returncode == 1
    assert "over 64 MiB" in result.stderr


def _offline():
    """The command prefix that runs without any network, or None where this machine cannot."""
    for prefix in (["unshare", "-n"], ["unshare", "-rn"]):
        if shutil.which("unshare") and subprocess.run(prefix + ["true"], capture_output=True).returncode == 0:
            return prefix
    return None


@pytest.mark.skipif(_offline() is None, reason="no network namespace here (unshare -n and unshare -rn fail)")
def test_prepared_run_completes_every_step_with_no_network(tmp_path, real_data):
    """``--prepare`` here, then the whole run inside a network namespace with no network, this
    venv's python standing in for the machine's, on the CPU. Smaller than the device's workload
    (200k Gaussians, 12 views at 320 × 240) so that it takes about a minute on two cores."""
    carried = tmp_path / "carried"
    prepared = _run("--prepare", timeout=300, PYTHON=sys.executable, DIR=str(carried),
                    SPLAT=str(REAL_DATA / "donut_fused.ply"))
    assert prepared.returncode == 0, prepared.stderr
    assert [p.name for p in (carried / "wheels").iterdir()] == ["plyfile-1.1.5-py3-none-any.whl"]
    out = tmp_path / "out"
    env = {"PYTHON": sys.executable, "DIR": str(carried), "OUT": str(out), "SITE": str(tmp_path / "site"),
           "DEVICE": "cpu", "SIZES": "200000", "VIEWS": "12", "WIDTH": "320", "HEIGHT": "240"}
    result = subprocess.run(_offline() + [str(SCRIPT)], capture_output=True, text=True, timeout=900, cwd=ROOT,
                            env={**os.environ, **env})
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    log = (out / "device-check.log").read_text()
    assert "device-check: every step passed" in log
    assert (tmp_path / "site" / "plyfile.py").exists()
    data = json.loads((out / "real_200000" / "real_scale.json").read_text())
    assert [r["variant"] for r in data["results"]] == ["full", "fast"]
    assert data["scene"]["source"].endswith("donut_fused.ply") and data["scene"]["size"] == 200_000
    table = (out / "device_vs_cpu.md").read_text()
    assert "pairgs_full_donut_fused_200k_12views_320x240" in table
