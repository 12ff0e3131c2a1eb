"""Bad input to `pairgs` as a real process: usage, arguments that are not UTF-8, Ctrl-C."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from conftest import ROOT

from fuzz.sandbox import FEATURES


def _cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "pairgs_ros.cli", *args], capture_output=True, cwd=ROOT,
                          timeout=120, **kwargs)


def _one_line(stderr: bytes, kind: str, text: bytes) -> None:
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(kind.encode() + b": ") and text in lines[0], stderr
    assert b"Traceback" not in stderr


def test_process_usage_error():
    result = _cli("query")
    assert result.returncode == 2 and result.stdout == b""
    _one_line(result.stderr, "error", b"the following arguments are required: scene, text")


@pytest.mark.parametrize("where", ["query", "scene path"])
def test_process_non_utf8_arguments(fuzz_scene, tmp_path, where):
    folder, _ = fuzz_scene
    args = [os.fsencode(folder), b"red \xff ball"] if where == "query" else [os.fsencode(tmp_path) + b"/\xff", b"red"]
    result = _cli("query", *args)
    assert result.returncode == 2 and result.stdout == b""
    expected = b"not valid UTF-8" if where == "query" else b"\\udcff: scene folder does not exist"
    _one_line(result.stderr, "error", expected)


def test_process_ctrl_c_mid_build_exits_130_and_leaves_nothing(fuzz_scene, tmp_path):
    """SIGINT to `pairgs build` of a scene whose views are repeated (a build of several seconds)."""
    source, _ = fuzz_scene
    folder = tmp_path / "slow"
    shutil.copytree(source, folder, ignore=shutil.ignore_patterns(".pairgs_cache"))
    cameras = json.loads((folder / "cameras.json").read_text())
    repeated = []
    for copy in range(600):  # a stage IN of several seconds: the interrupt lands inside it
        for camera in cameras:
            repeated.append(dict(camera, id=len(repeated), img_name=f"{camera['img_name']}_{copy}"))
            for suffix in ("_f.npy", "_s.npy"):
                os.link(folder / FEATURES / f"{camera['img_name']}{suffix}",
                        folder / FEATURES / f"{camera['img_name']}_{copy}{suffix}")
    (folder / "cameras.json").write_text(json.dumps(repeated + cameras))
    cache = tmp_path / "cache"
    # SIGINT as at a terminal even when the test runner was started in the background, where the
    # shell leaves it ignored (and Python then installs no KeyboardInterrupt handler).
    child = subprocess.Popen([sys.executable, "-m", "pairgs_ros.cli", "build", str(folder), "--cache-dir", str(cache)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Stage IN over the repeated views takes several seconds even on a fast machine; an interrupt
    # that lands earlier (during the imports) must end the same way.
    time.sleep(2.5)
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=60)
    # 130, or killed by SIGINT itself (a shell reports 130 for both): CPython ends that way when
    # the interrupt landed in code an extension module ran during the imports, even though
    # pairgs caught it and said so.
    assert child.returncode in (130, -signal.SIGINT) and out == b"", (out, err)
    messages = err
    _one_line(messages, "error", b"interrupted")
    assert not cache.exists() or os.listdir(cache) == []
