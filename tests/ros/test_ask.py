"""``pairgs ask`` from another process: the answer of a running node, its target cloud written;
no node, a bad query."""

import json
import subprocess
import sys

import numpy as np
from conftest import ROOT
from node_process import client_and_node, new_domain, node_env


def _ask(domain, *args, timeout=60):
    return subprocess.run([sys.executable, "-m", "pairgs_ros.cli", "ask", *args], env=node_env(domain), cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_ask_a_running_node_and_write_its_target(toy_model, tmp_path):
    from plyfile import PlyData

    folder, _, cache, _ = toy_model
    with client_and_node("-p", f"scene_dir:={folder}", "-p", f"cache_dir:={cache}") as (client, _):
        client.wait_ready(120)
        domain = client.domain_id
        result = _ask(domain, "red ball", "--out", str(tmp_path / "t.ply"), "--json")
        assert result.returncode == 0 and result.stderr == "", result.stderr
        last = json.loads(result.stdout.splitlines()[0])
        assert last["text"] == "red ball" and last["match"] and last["points"] > 0
        assert f"wrote {tmp_path / 't.ply'}: {last['points']} points" in result.stdout
        vertex = PlyData.read(str(tmp_path / "t.ply"))["vertex"]
        assert len(vertex) == last["points"] and vertex.data.dtype.names == ("x", "y", "z")
        _, points, _ = client.ask("red ball")  # what a ROS subscriber receives
        np.testing.assert_array_equal(np.column_stack([vertex["x"], vertex["y"], vertex["z"]]), points)
        plain = _ask(domain, "red ball")
        assert plain.returncode == 0 and plain.stdout.startswith(f"'red ball': {last['points']} points, score ")
        bad = _ask(domain, '{"text": "a", "colour": "red"}')
        assert bad.returncode == 2 and bad.stdout == ""
        assert bad.stderr.splitlines() == ["error: /pairgs: the node answered with an error: unknown JSON query "
                                           "field(s): colour"], bad.stderr


def test_ask_without_a_node_says_so():
    result = _ask(new_domain(), "red ball", "--timeout", "2")
    assert result.returncode == 2 and result.stdout == "" and "Traceback" not in result.stderr
    assert result.stderr.splitlines() == ["error: no node listens on /pairgs/query within 2 s (is it running, in "
                                          "this ROS_DOMAIN_ID?)"], result.stderr
