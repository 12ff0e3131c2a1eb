"""The status board and the diagnostic, derived from the lifecycle state and the build state
(no ROS running: a list stands for the publisher)."""

import json

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from pairgs_ros.ros.envelope import open_envelope
from pairgs_ros.ros.mailbox import Mailbox
from pairgs_ros.ros.status import StatusBoard

SUMMARY = {"gaussians": 15000, "nodes": 420, "cache_hit": True, "build_s": 0.8, "timings": {"IN": 0.1}}


class Loaded:
    def summary(self):
        return dict(SUMMARY)


class Machine:
    label = "unconfigured"


@pytest.fixture
def board():
    machine, published = Machine(), []
    publisher = type("Publisher", (), {"publish": lambda self, message: published.append(json.loads(message.data))})
    board = StatusBoard(publisher(), lambda: machine.label, "/data/scene", can_publish=lambda: True)
    return board, machine, published


@pytest.mark.parametrize("lifecycle, build, expected", [
    ("unconfigured", {}, ("unconfigured", "not configured", "warn", "unconfigured: not answering queries")),
    ("configuring", {"build": "configure", "stage": "IN"},
     ("building", "building its model (stage IN)", "warn", "building the model (stage IN)")),
    ("unconfigured", {"error": "point_cloud.ply: early end-of-file"},
     ("error", "point_cloud.ply: early end-of-file", "error", "point_cloud.ply: early end-of-file")),
    ("configuring", {"loaded": Loaded()}, ("inactive", "inactive", "warn", "inactive: not answering queries")),
    ("inactive", {"loaded": Loaded()}, ("inactive", "inactive", "warn", "inactive: not answering queries")),
    ("active", {"loaded": Loaded()}, ("ready", None, "ok", "ready")),
    ("active", {"loaded": Loaded(), "build": "rebuild", "stage": "HC"}, ("ready", None, "warn", "building the model (stage HC)")),
    ("active", {"loaded": Loaded(), "rebuild_error": "disk full"},
     ("ready", None, "warn", "degraded: rebuild failed, serving the previous model (disk full)")),
    ("deactivating", {"loaded": Loaded()}, ("inactive", "inactive", "warn", "inactive: not answering queries")),
    ("finalized", {}, ("finalized", "not configured", "warn", "finalized: not answering queries")),
])
def test_state_refusal_and_health_follow_one_state(board, lifecycle, build, expected):
    board, machine, _ = board
    machine.label = lifecycle
    board.set(**build)
    label, refusal, level, message = expected
    status = board.snapshot()
    assert (status["state"], status["lifecycle"]) == (label, lifecycle)
    assert (board.refusal() is None) if refusal is None else (refusal in board.refusal())
    assert board.health()[:2] == (level, message)
    model = {key: status[key] for key in SUMMARY}
    assert model == (SUMMARY if "loaded" in build else dict.fromkeys(SUMMARY))
    assert status["rebuilding"] is (build.get("build") == "rebuild")


def test_set_is_silent_update_and_record_publish(board):
    board, machine, published = board
    board.set(build="configure", stage="discover")
    assert published == []
    machine.label = "configuring"
    board.update(stage="IN", progress=0.0)
    assert [(s["state"], s["lifecycle"], s["stage"]) for s in published] == [("building", "configuring", "IN")]
    Mailbox(board.record).refuse(open_envelope("red ball"), board.refusal())
    assert published[-1]["queries_refused"] == 1 and "building its model" in published[-1]["last_query"]["error"]


def test_nothing_is_published_once_the_context_is_shut_down():
    published = []
    publisher = type("Publisher", (), {"publish": lambda self, message: published.append(message)})
    board = StatusBoard(publisher(), lambda: "active", "", can_publish=lambda: False)
    board.update(stage="IN")
    assert published == [] and board.snapshot()["stage"] == "IN"


def test_diagnostic_counts_and_latency(board):
    board, machine, _ = board
    machine.label = "active"
    board.set(loaded=Loaded())
    mailbox = Mailbox(board.record)
    for latency in (12.5, 7.25, 30.0):
        mailbox.record({"points": 10, "latency_ms": latency}, open_envelope("red ball"), "answered")
    for text in "abc":  # a and b superseded
        mailbox.put(open_envelope(text), 0.0)
    mailbox.refuse(open_envelope("d"), "not now")
    mailbox.record({"error": "query is empty"}, open_envelope(""), "failed")  # no latency: the last answered one stays
    array = board.diagnostic("pairgs: /pairgs")
    (status,) = array.status
    values = {pair.key: pair.value for pair in status.values}
    assert (status.level, status.message, status.name, status.hardware_id) == (
        DiagnosticStatus.OK, "ready", "pairgs: /pairgs", "/data/scene")
    assert values == {"state": "ready", "lifecycle": "active", "gaussians": "15000", "tree nodes": "420",
                      "cache hit": "True", "build seconds": "0.8", "last query latency ms": "30.0",
                      "queries answered": "3", "queries dropped": "2", "queries refused": "1",
                      "queries failed": "1"}
