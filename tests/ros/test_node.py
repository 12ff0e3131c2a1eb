"""The node across processes: real rclpy, its own ROS_DOMAIN_ID, discovery on localhost only."""

import os
import random
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from conftest import ROOT
from sensor_msgs.msg import PointCloud2, PointField

from msg_adapters import pointcloud2_to_xyz
from pairgs_ros.io.scene import read_ply
from pairgs_ros.params import PairGSParams
from pairgs_ros.pipeline import load_cached
from pairgs_ros.ros.client import QueryClient
from pairgs_ros.ros.node import NODE_PARAMETERS, PAIRGS_NODE_PARAMETERS
from pairgs_ros.ros.qos import latched_qos
from pairgs_ros.transform import Sim3

SIM3 = {"scale": 2.0, "rotation": [0.0, 0.0, float(np.sin(np.pi / 4)), float(np.cos(np.pi / 4))],
        "translation": [1.0, -2.0, 0.5]}


def _env(domain):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def _start(domain, *ros_args):
    return subprocess.Popen([sys.executable, "-m", "pairgs_ros.ros.node", "--ros-args", *ros_args], env=_env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _rss_mb(pid):
    with open(f"/proc/{pid}/status") as handle:
        return next(int(line.split()[1]) for line in handle if line.startswith("VmRSS")) / 1024


@pytest.fixture(scope="module")
def running(toy_scene_dir, tmp_path_factory):
    folder, toy = toy_scene_dir
    cache = tmp_path_factory.mktemp("node_cache")
    domain = random.randint(100, 200)
    client = QueryClient(domain_id=domain)  # before the node: it sees every status
    node = _start(domain, "--params-file", str(ROOT / "params" / "pairgs.yaml"),
                  "-p", f"scene_dir:={folder}", "-p", f"cache_dir:={cache}", "-p", "publish_colored:=true",
                  "-p", "frame_id:=robot_base", "-p", f"scene_scale:={SIM3['scale']}",
                  "-p", f"scene_rotation:={SIM3['rotation']}", "-p", f"scene_translation:={SIM3['translation']}")
    try:
        ready = client.spin_until(lambda: node.poll() is not None or (
            client.status is not None and client.status.get("state") in ("ready", "error")), 240)
        assert ready and node.poll() is None, f"node did not start: {node.stdout.read() if node.poll() is not None else ''}"
        client.wait_ready(10)
        yield client, node, folder, cache, toy, domain
    finally:
        client.close()
        node.terminate()
        node.wait(timeout=20)


def test_states_reported_while_building(running):
    client, _, _, _, _, _ = running
    states = [state for state, _ in client.states]
    assert states[-1] == "ready" and "building" in states
    stages = {stage for state, stage in client.states if state == "building"}
    assert {"IN", "SP", "PA", "HC", "SR"} <= stages


def _field_layout(message):
    return [(f.name, f.offset, f.datatype, f.count) for f in message.fields]


def test_target_layout_and_points(running):
    client, _, folder, cache, toy, _ = running
    last, points, latency = client.ask("red ball")
    message = client.target
    assert _field_layout(message) == [("x", 0, PointField.FLOAT32, 1), ("y", 4, PointField.FLOAT32, 1),
                                      ("z", 8, PointField.FLOAT32, 1)]
    assert (message.height, message.point_step, message.is_bigendian) == (1, 12, False)
    assert message.width == len(points) == last["points"] > 0 and message.row_step == 12 * message.width
    assert message.header.frame_id == "robot_base"
    raw = np.frombuffer(bytes(message.data), dtype="<f4").reshape(-1, 3)  # what GraspGen-style consumers do
    np.testing.assert_array_equal(raw, points)
    model = load_cached(folder, PairGSParams(), cache_dir=str(cache))
    indices = np.unique(np.concatenate([model.tree.members(n) for n in last["nodes"]]))
    expected = Sim3(**SIM3).apply(read_ply(folder / "point_cloud" / "iteration_0" / "point_cloud.ply").means[indices])
    np.testing.assert_allclose(np.sort(raw, axis=0), np.sort(expected, axis=0), atol=1e-5)
    assert latency < 5.0 and last["latency_ms"] > 0 and len(last["alternatives"]) == 5


def test_colored_and_background(running):
    client, _, _, _, toy, domain = running
    colored = QueryClient(domain_id=domain, background=True)
    try:
        received = {}
        colored.node.create_subscription(PointCloud2, "/pairgs/target_colored", lambda m: received.update(c=m),
                                         latched_qos())
        colored.wait_ready(30)
        last, points, _ = colored.ask("book")
        # Transient-local delivery first hands over the previous answer's clouds: wait for this one's.
        assert colored.spin_until(lambda: "c" in received and colored.background is not None
                                  and received["c"].width == last["points"]
                                  and colored.background.width + last["points"] == len(toy.scene), 10)
        message = received["c"]
        assert _field_layout(message)[3] == ("rgb", 12, PointField.FLOAT32, 1) and message.point_step == 16
    finally:
        colored.close()


def test_late_subscriber_gets_the_last_answer(running):
    client, _, _, _, _, domain = running
    last, points, _ = client.ask("green mug")
    late = QueryClient(domain_id=domain)
    try:
        assert late.spin_until(lambda: late.target is not None and late.status is not None
                               and late.status.get("last_query", {}).get("text") == "green mug", 15)
        np.testing.assert_array_equal(pointcloud2_to_xyz(late.target), points)
    finally:
        late.close()


@pytest.mark.parametrize("query, message", [
    ("", "query is empty"), ("   ", "query is empty"), ("x" * 5000, "longer than 4096 bytes"),
    ("{not json", "not valid JSON"), ({"text": "book", "mode": "everything"}, "unknown query mode"),
    ({"mode": "best"}, '"text" string'), ({"text": "book", "min_score": "high"}, "min_score must be a finite number"),
])
def test_bad_queries_report_errors(running, query, message):
    client, node, _, _, _, _ = running
    last, points, latency = client.ask(query)
    assert message in last["error"] and len(points) == 0
    assert node.poll() is None and client.status["state"] == "ready"


def test_json_query_and_min_score(running):
    client, _, _, _, _, _ = running
    last, points, _ = client.ask({"text": "red balls", "mode": "plural"})
    assert last["mode"] == "plural" and len(last["nodes"]) >= 2
    last, points, _ = client.ask({"text": "a purple elephant", "min_score": 0.99})
    assert last["nodes"] == [] and len(points) == 0


def test_flood_keeps_the_node_alive_and_answering(running):
    client, node, _, _, _, _ = running
    before = _rss_mb(node.pid)
    end = time.monotonic() + 10.0
    sent = 0
    while time.monotonic() < end:  # about 1 kHz for 10 s
        client.send(f"red ball {sent % 7}")
        sent += 1
        client.executor.spin_once(timeout_sec=0)
        time.sleep(0.001)
    assert sent > 3000
    last, points, _ = client.ask("a book", timeout=60)
    assert last["text"] == "a book" and len(points) > 0 and node.poll() is None
    assert _rss_mb(node.pid) - before < 100


def test_parameter_file_lists_every_parameter():
    with open(ROOT / "params" / "pairgs.yaml") as handle:
        params = yaml.safe_load(handle)["pairgs"]["ros__parameters"]
    assert set(params) == set(NODE_PARAMETERS) | set(PAIRGS_NODE_PARAMETERS)
    defaults = PairGSParams()
    for name in PAIRGS_NODE_PARAMETERS:
        assert params[name] == getattr(defaults, name)


@pytest.mark.parametrize("args, message", [
    (["-p", "scene_dir:=/nonexistent/scene"], "scene folder does not exist"),
    ([], "scene_dir is not set"),
    (["-p", "scene_dir:={folder}", "-p", "query_mode:=all"], "query_mode='all'"),
    (["-p", "scene_dir:={folder}", "-p", "scene_scale:=-1.0"], "scene_scale=-1.0: expected a number > 0"),
])
def test_bad_configuration_fails_fast(toy_scene_dir, args, message):
    folder, _ = toy_scene_dir
    node = _start(random.randint(100, 200), *[a.format(folder=folder) for a in args])
    output, _ = node.communicate(timeout=60)
    assert node.returncode == 2
    errors = [line for line in output.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and message in errors[0] and "Traceback" not in output


def test_unloadable_scene_exits_2(tmp_path, toy_scene_dir):
    import shutil

    folder, _ = toy_scene_dir
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken, ignore=shutil.ignore_patterns(".pairgs_cache"))
    ply = broken / "point_cloud" / "iteration_0" / "point_cloud.ply"
    ply.write_bytes(ply.read_bytes()[:5000])
    node = _start(random.randint(100, 200), "-p", f"scene_dir:={broken}")
    output, _ = node.communicate(timeout=120)
    assert node.returncode == 2
    assert "early end-of-file" in output and "Traceback" not in output
