"""The managed node (autostart false) driven from another process: transitions, refusals,
read-only build parameters, and configure failures that leave the node up and saying why."""

import shutil
import subprocess
import sys

import pytest
from node_process import client_and_node, node_env


@pytest.fixture(scope="module")
def managed(toy_model):
    folder, _, cache, _ = toy_model
    with client_and_node("-p", "autostart:=false", "-p", f"scene_dir:={folder}",
                         "-p", f"cache_dir:={cache}") as (client, node):
        client.wait_state(("unconfigured",), 60)
        yield client, node, folder


def _refused(client, query, reason):
    last, points, _ = client.ask(query)
    assert last.get("refused") and reason in last["error"] and len(points) == 0, last


def test_transitions_from_another_process(managed):
    client, node, folder = managed
    assert client.lifecycle_state() == "unconfigured"
    _refused(client, "red ball", "not configured")
    assert client.change_state("activate") is False  # not available from unconfigured; the node lives on
    assert client.trigger("rebuild") == (False, "no model to rebuild: configure the node first")
    assert "read-only parameter: scene_dir" in client.set_parameters({"scene_dir": "/elsewhere"})["scene_dir"]
    assert client.change_state("configure") is True
    assert client.lifecycle_state() == "inactive"
    assert client.spin_until(lambda: client.status["state"] == "inactive", 10), client.status
    assert client.status["cache_hit"] is True and client.status["lifecycle"] == "inactive"
    _refused(client, "red ball", "inactive")
    assert client.trigger("clear") == (False, "the node is not active")
    assert client.change_state("activate") is True and client.lifecycle_state() == "active"
    client.wait_ready(10)
    last, points, _ = client.ask("red ball")
    assert len(points) > 0 and "error" not in last
    assert client.change_state("deactivate") is True
    _refused(client, "red ball", "inactive")
    assert client.change_state("activate") is True
    assert len(client.ask("green mug")[1]) > 0
    assert client.change_state("deactivate") is True and client.change_state("cleanup") is True
    assert client.lifecycle_state() == "unconfigured"
    assert client.spin_until(lambda: client.status["state"] == "unconfigured", 10), client.status
    assert client.status["gaussians"] is None and client.status["lifecycle"] == "unconfigured"
    _refused(client, "red ball", "not configured")
    output = subprocess.run([sys.executable, "-m", "pairgs_ros.cli", "lifecycle", "get"],
                            env=node_env(client.domain_id), capture_output=True, text=True, timeout=60)
    assert (output.returncode, output.stdout.strip()) == (0, "unconfigured"), output.stderr


@pytest.mark.parametrize("fault, message", [
    ("cache_dir_is_a_file", "cannot be created"),
    ("corrupt_features", "view_0003_f.npy"),
    ("missing_checkpoint", "OpenCLIP weights for ViT-B-16/laion2b_s34b_b88k not found"),
])
def test_configure_failure_leaves_the_node_up_with_the_error(toy_model, tmp_path, fault, message):
    folder, _, cache, _ = toy_model
    values = {"scene_dir": folder, "cache_dir": cache}
    if fault == "cache_dir_is_a_file":
        (tmp_path / "a_file").write_text("not a folder")
        values["cache_dir"] = tmp_path / "a_file" / "cache"
    elif fault == "corrupt_features":
        scene = tmp_path / "scene"
        shutil.copytree(folder, scene, ignore=shutil.ignore_patterns(".pairgs_cache"))
        (scene / "language_features" / "view_0003_f.npy").write_bytes(b"\x93NUMPY garbage")
        values.update(scene_dir=scene, cache_dir=tmp_path / "cache")
    else:
        values.update(text_encoder="openclip", clip_checkpoint=tmp_path / "no_such_checkpoint.pt")
    arguments = [item for name, value in values.items() for item in ("-p", f"{name}:={value}")]
    with client_and_node("-p", "autostart:=false", *arguments) as (client, node):
        client.wait_state(("unconfigured",), 60)
        assert client.change_state("configure") is False
        assert client.lifecycle_state() == "unconfigured" and node.poll() is None
        status = client.wait_state(("error",), 10)
        assert status["lifecycle"] == "unconfigured" and message in status["message"]
        last, points, _ = client.ask("red ball")  # every later query gets the error
        assert message in last["error"] and len(points) == 0
        if fault != "cache_dir_is_a_file":
            return  # the command line client, once
        output = subprocess.run([sys.executable, "-m", "pairgs_ros.cli", "lifecycle", "configure"],
                                env=node_env(client.domain_id), capture_output=True, text=True, timeout=120)
        assert output.returncode == 1 and message in output.stdout and "Traceback" not in output.stderr
