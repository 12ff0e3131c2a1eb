"""Bad input to pairgs_node: start-up parameters, queries, a cache folder that is a file."""

from typing import List

import pytest
from node_process import client_and_node, new_domain, start_node

from fuzz.sandbox import Work


def _node_output_lines(output: str) -> List[str]:
    return [line for line in output.splitlines() if "error" in line.lower() or "warn" in line.lower()]


@pytest.mark.parametrize("args, message", [
    (["-p", "scene_dir:={file}"], "is a file, not a scene folder"),
    (["-p", "scene_dir:={folder}", "-p", "k:=ten"], "parameter k='ten': expected an integer"),
    (["-p", "scene_dir:={folder}", "-p", "rho_min:=2.0"], "parameter rho_min=2.0: expected a number in [0, 1]"),
    (["-p", "scene_dir:={folder}", "-p", "min_score:=nan"], "parameter min_score=nan: expected a finite number"),
], ids=["scene-dir-is-a-file", "k-word", "rho-min-out-of-range", "min-score-nan"])
def test_node_start_up_errors_exit_2_before_spinning(fuzz_scene, tmp_path, args, message):
    folder, _ = fuzz_scene
    (tmp_path / "a_file").write_text("x")
    node = start_node(new_domain(), *[a.format(folder=folder, file=tmp_path / "a_file") for a in args])
    output, _ = node.communicate(timeout=60)
    assert node.returncode == 2 and "Traceback" not in output, output
    lines = _node_output_lines(output)
    assert len(lines) == 1 and message in lines[0], output


@pytest.fixture(scope="module")
def ready_node(fuzz_scene, tmp_path_factory):
    """pairgs_node on the fuzz scene, ready from its cached model."""
    work = Work(fuzz_scene, tmp_path_factory.mktemp("node"), None)
    work.model()
    with client_and_node("-p", f"scene_dir:={work.scene}") as (client, node):
        client.wait_ready(120)
        yield client, node


@pytest.mark.parametrize("query, message", [
    ({"text": "red ball", "min_score": True}, "min_score must be a finite number, got True"),
    ('{"text": "red ball", "min_score": NaN}', "holds NaN"),
    ('{"text": "a", "mode": ' + "[" * 2000, "nested too deeply"),
    ({"text": "a", "colour": "red"}, "unknown JSON query field(s): colour"),
    ({"text": 5}, '"text" string'),
], ids=["json-true-min-score", "json-nan", "json-deep", "json-unknown-field", "json-text-not-a-string"])
def test_node_bad_queries_error_in_status(ready_node, query, message):
    client, node = ready_node
    last, points, _ = client.ask(query)
    assert message in last["error"] and "\n" not in last["error"] and len(points) == 0
    assert node.poll() is None and client.status["state"] == "ready"


def test_node_cache_dir_that_is_a_file_errors_in_status_and_stays_up(fuzz_scene, tmp_path):
    folder, _ = fuzz_scene
    (tmp_path / "a_file").write_text("x")
    with client_and_node("-p", f"scene_dir:={folder}", "-p", f"cache_dir:={tmp_path / 'a_file'}") as (client, node):
        status = client.wait_state(("error",), 60)
        assert "is a file, not a cache folder" in status["message"] and "\n" not in status["message"]
        last, points, _ = client.ask("red ball")
        assert "is a file, not a cache folder" in last["error"] and node.poll() is None


def test_node_uses_the_scene_s_remembered_parameters_and_given_ones_win(fuzz_scene, tmp_path):
    """A scene built with tau_iou=0.05 is served from that model without -p tau_iou:=0.05; a value
    given at start builds its own model."""
    from pairgs_ros.params import PairGSParams
    from pairgs_ros.pipeline import build

    folder, _ = fuzz_scene
    cache = tmp_path / "cache"
    build(folder, PairGSParams(tau_iou=0.05), cache_dir=str(cache), progress=False)
    for given, hit, models in (([], True, 1), (["-p", "tau_iou:=0.3"], False, 2)):
        with client_and_node("-p", f"scene_dir:={folder}", "-p", f"cache_dir:={cache}", *given) as (client, node):
            status = client.wait_ready(120)
        assert status["cache_hit"] is hit and len(list(cache.glob("model-*.npz"))) == models, status
