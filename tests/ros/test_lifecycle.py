"""The managed node (autostart false) driven from another process: transitions, refusals, build
parameters while unconfigured, and configure failures that leave the node up and saying why."""

import shutil
import subprocess
import sys

import pytest
from node_process import new_domain, node_env, start_node, stop_node

from pairgs_ros.ros.client import QueryClient


@pytest.fixture(scope="module")
def managed(toy_model, tmp_path_factory):
    folder, toy, cache, _ = toy_model
    domain = new_domain()
    client = QueryClient(domain_id=domain)
    node = start_node(domain, "-p", "autostart:=false", "-p", f"cache_dir:={cache}")
    try:
        client.wait_state(("unconfigured",), 60)
        yield client, node, folder, cache, domain, tmp_path_factory.mktemp("broken")
    finally:
        client.close()
        stop_node(node)


def _refused(client, query, reason):
    last, points, _ = client.ask(query)
    assert last.get("refused") and reason in last["error"] and len(points) == 0, last


def test_transitions_from_another_process(managed):
    client, node, folder, cache, domain, _ = managed
    assert client.lifecycle_state() == "unconfigured"
    _refused(client, "red ball", "not configured")
    assert client.change_state("activate") is False  # not available from unconfigured; the node lives on
    assert client.trigger("rebuild") == (False, "no model to rebuild: configure the node first")
    assert client.set_parameters({"scene_dir": str(folder)}) == {}  # build parameters: while unconfigured
    assert client.change_state("configure") is True
    assert client.lifecycle_state() == "inactive" and client.status["state"] == "inactive"
    assert client.status["cache_hit"] is True
    _refused(client, "red ball", "inactive")
    assert client.trigger("clear") == (False, "the node is not active")
    assert "read-only" in client.set_parameters({"scene_dir": "/elsewhere"})["scene_dir"]
    assert client.change_state("activate") is True and client.lifecycle_state() == "active"
    client.wait_ready(10)
    last, points, _ = client.ask("red ball")
    assert len(points) > 0 and "error" not in last
    assert client.change_state("deactivate") is True
    _refused(client, "red ball", "inactive")
    assert client.change_state("activate") is True
    assert len(client.ask("green mug")[1]) > 0
    assert client.change_state("deactivate") is True and client.change_state("cleanup") is True
    assert client.lifecycle_state() == "unconfigured" and client.status["gaussians"] is None
    _refused(client, "red ball", "not configured")
    output = subprocess.run([sys.executable, "-m", "pairgs_ros.cli", "lifecycle", "get"], env=node_env(domain),
                            capture_output=True, text=True, timeout=60)
    assert (output.returncode, output.stdout.strip()) == (0, "unconfigured"), output.stderr


@pytest.mark.parametrize("fault, message", [
    ("cache_dir_is_a_file", "cannot be created"),
    ("corrupt_features", "view_0003_f.npy"),
    ("missing_checkpoint", "OpenCLIP weights for ViT-B-16/laion2b_s34b_b88k not found"),
])
def test_configure_failure_leaves_the_node_up_with_the_error(managed, fault, message):
    client, node, folder, cache, domain, broken = managed
    values = {"scene_dir": str(folder), "cache_dir": str(cache), "text_encoder": "auto", "clip_checkpoint": ""}
    if fault == "cache_dir_is_a_file":
        (broken / "a_file").write_text("not a folder")
        values["cache_dir"] = str(broken / "a_file" / "cache")
    elif fault == "corrupt_features":
        scene = broken / "scene"
        if not scene.exists():
            shutil.copytree(folder, scene, ignore=shutil.ignore_patterns(".pairgs_cache"))
            (scene / "language_features" / "view_0003_f.npy").write_bytes(b"\x93NUMPY garbage")
        values.update(scene_dir=str(scene), cache_dir=str(broken / "cache"))
    else:
        values.update(text_encoder="openclip", clip_checkpoint=str(broken / "no_such_checkpoint.pt"))
    assert client.lifecycle_state() == "unconfigured"
    assert client.set_parameters(values) == {}
    assert client.change_state("configure") is False
    assert client.lifecycle_state() == "unconfigured" and node.poll() is None
    assert client.status["state"] == "error" and message in client.status["message"]
    last, points, _ = client.ask("red ball")  # every later query gets the error
    assert message in last["error"] and len(points) == 0
    if fault != "cache_dir_is_a_file":
        return  # the command line client, once
    output = subprocess.run([sys.executable, "-m", "pairgs_ros.cli", "lifecycle", "configure"],
                            env=node_env(domain), capture_output=True, text=True, timeout=120)
    assert output.returncode == 1 and message in output.stdout and "Traceback" not in output.stderr
