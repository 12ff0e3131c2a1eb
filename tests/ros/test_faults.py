"""The node under faults, in child processes: signals during a build, kill -9 and restart, files
that fail while configuring, bad parameters at start-up. Bounded waits throughout."""

import os
import shutil
import signal
import time

import pytest
from node_process import client_and_node, new_domain, start_node, stop_node

from pairgs_ros.params import STAGES
from pairgs_ros.ros.node import STOP_GRACE_S


def _wait_building(client, node, timeout=120):
    """Until the node reports a build stage (IN and later: numba kernels are running)."""
    assert client.spin_until(lambda: node.poll() is not None or (
        client.status is not None and (client.status.get("stage") in STAGES or client.status.get("state") == "ready")),
        timeout), client.status
    assert node.poll() is None, stop_node(node)
    assert client.status.get("state") == "building", f"the build ended before the client saw it: {client.status}"


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_during_build_exits_without_waiting_and_writes_nothing(slow_scene, tmp_path, signum):
    cache = tmp_path / "cache"
    with client_and_node("-p", f"scene_dir:={slow_scene}", "-p", f"cache_dir:={cache}") as (client, node):
        _wait_building(client, node)
        assert client.lifecycle_state(timeout=5) == "configuring"  # answered while configure waits
        last, _, _ = client.ask("red ball", timeout=10)
        assert "building its model" in last["error"]
        sent = time.monotonic()
        node.send_signal(signum)
        output, _ = node.communicate(timeout=60)  # the helper checks it for tracebacks on leaving
        elapsed = time.monotonic() - sent
    # The build is cancelled, not waited for: its model is never ready, nothing reaches the
    # cache. The exit takes about a second on an idle machine (docs/ros.md, Faults); the bound
    # here only catches a node that hangs.
    assert node.returncode == 0 and "model ready" not in output, output
    assert elapsed < STOP_GRACE_S + 10, f"exit took {elapsed:.1f} s"
    assert not cache.exists() or os.listdir(cache) == []


def test_kill_9_mid_build_then_restart_builds_and_answers(slow_scene, tmp_path):
    cache = tmp_path / "cache"
    arguments = ("-p", f"scene_dir:={slow_scene}", "-p", f"cache_dir:={cache}")
    with client_and_node(*arguments) as (client, node):
        _wait_building(client, node)
        node.kill()
        node.wait(timeout=10)
    assert not cache.exists() or not [f for f in os.listdir(cache) if f.endswith(".npz")]
    with client_and_node(*arguments) as (client, node):
        client.wait_ready(240)
        assert {"IN", "SP", "PA", "HC", "SR"} <= {stage for state, stage in client.states if state == "building"}
        assert client.status["cache_hit"] is False
        last, points, _ = client.ask("red ball")
        assert len(points) > 0 and "error" not in last


def test_unreadable_scene_found_while_configuring_keeps_the_node_up(tmp_path, toy_scene_dir):
    folder, _ = toy_scene_dir
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken, ignore=shutil.ignore_patterns(".pairgs_cache"))
    ply = broken / "point_cloud" / "iteration_0" / "point_cloud.ply"
    ply.write_bytes(ply.read_bytes()[:5000])
    with client_and_node("-p", f"scene_dir:={broken}") as (client, node):
        status = client.wait_state(("error",), 120)
        assert "early end-of-file" in status["message"] and status["lifecycle"] == "unconfigured"
        assert client.lifecycle_state() == "unconfigured"
        last, points, _ = client.ask("red ball")
        assert "early end-of-file" in last["error"] and node.poll() is None


@pytest.mark.parametrize("args, message", [
    (["-p", "scene_dir:=/nonexistent/scene"], "scene folder does not exist"),
    ([], "scene_dir is not set"),
    (["-p", "scene_dir:={folder}", "-p", "query_mode:=all"], "query_mode='all'"),
    (["-p", "scene_dir:={folder}", "-p", "scene_scale:=-1.0"], "scene_scale=-1.0: expected a number > 0"),
    (["-p", "scene_dir:={folder}", "-p", "target_outlier_k:=1.5"], "target_outlier_k=1.5: expected an integer"),
    (["-p", "scene_dir:={folder}", "-p", "feature_level:=7"], "feature_level=7: expected an integer in [0, 3]"),
])
def test_bad_configuration_fails_fast(toy_scene_dir, args, message):
    folder, _ = toy_scene_dir
    node = start_node(new_domain(), *[a.format(folder=folder) for a in args])
    output, _ = node.communicate(timeout=60)
    assert node.returncode == 2
    errors = [line for line in output.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and message in errors[0] and "Traceback" not in output
