"""The scene follows the robot, across processes: ``~/remove_target``, ``~/move_target`` and
``~/reset_edits`` on a node serving a copy of the toy model (the edit log is written beside it),
and the edits surviving a restart. Real rclpy, its own ROS_DOMAIN_ID, localhost only."""

import contextlib
import os
import shutil

import numpy as np
import pytest
from geometry_msgs.msg import TransformStamped
from node_process import client_and_node, stop_node
from sensor_msgs.msg import PointCloud2

from msg_adapters import pointcloud2_to_xyz
from pairgs_ros.edits import EditLog, edits_path
from pairgs_ros.io.discovery import discover
from pairgs_ros.ros.qos import latched_qos


@pytest.fixture
def own_cache(toy_model, tmp_path):
    folder, toy, cache, _ = toy_model
    copy = tmp_path / "cache"
    shutil.copytree(cache, copy)
    return folder, toy, copy


@contextlib.contextmanager
def _node(folder, cache):
    """(client, node) with the client also receiving ``~/background`` (as ``client.background``)."""
    with client_and_node("-p", f"scene_dir:={folder}", "-p", f"cache_dir:={cache}") as (client, node):
        client.background = None
        client.node.create_subscription(PointCloud2, "/pairgs/background",
                                        lambda message: setattr(client, "background", message), latched_qos())
        yield client, node


def _ready(client, node):
    assert client.spin_until(lambda: node.poll() is not None or (
        client.status is not None and client.status.get("state") in ("ready", "error")), 120), stop_node(node)
    client.wait_ready(10)


def _background_of(client, last):
    assert client.spin_until(lambda: client.background is not None and (
        client.background.header.stamp.sec, client.background.header.stamp.nanosec) == tuple(last["stamp"]), 10)
    return pointcloud2_to_xyz(client.background)


def test_removed_target_stays_removed_across_a_restart_until_reset(own_cache):
    folder, toy, cache = own_cache
    log_path = edits_path(str(cache), discover(folder))
    with _node(folder, cache) as (client, node):
        _ready(client, node)
        assert client.trigger("remove_target") == (False, "no target to edit: ask for one first (the last answer "
                                                          "selected nothing)")
        last, mug, _ = client.ask("mug")
        assert last["match"] and len(mug)
        selected = last["selected"]
        success, message = client.trigger("remove_target")
        assert success and message == f"{selected} Gaussians of 'mug' removed from the scene", message
        assert client.spin_until(lambda: client.answers[-1].get("edit") == "remove", 10)
        assert client.answers[-1]["removed"] == selected and client.target.width == 0  # the stale target cleared
        assert client.status["gaussians"] == len(toy.scene) - selected
        assert client.status["edits"] == {"edits": 1, "removed": selected, "moved": 0}
        assert client.trigger("remove_target")[0] is False  # the last target is gone
        for text in ("mug", "the coffee mug"):  # not the box, which shares some of the mug's views
            last, points, _ = client.ask(text)
            assert last["match"] is False and len(points) == 0 and _removed(last["reason"])
        background = _background_of(client, last)
        assert len(background) == len(toy.scene) - selected
        assert not (np.abs(background[:, None, :] - mug[None, :10, :]).sum(axis=2) < 1e-7).any()
        last, points, _ = client.ask({"texts": ["mug", "book"]})  # a batch: the book only
        mug_part, book_part = last["answers"]
        assert mug_part["points"] == 0 and _removed(mug_part["reason"]) and book_part["match"]
        assert len(points) == book_part["points"] > 0
    assert len(EditLog.load(log_path, len(toy.scene)).edits) == 1

    with _node(folder, cache) as (client, node):  # a restart serves the edited scene
        _ready(client, node)
        assert client.status["gaussians"] == len(toy.scene) - selected and client.status["cache_hit"] is True
        last, points, _ = client.ask("mug")
        assert last["match"] is False and len(points) == 0 and _removed(last["reason"])
        assert client.trigger("reset_edits") == (True, "edits undone: the scene is served as it was built")
        assert client.status["gaussians"] == len(toy.scene) and client.status["edits"]["edits"] == 0
        last, points, _ = client.ask("mug")
        assert last["match"] and len(points) == len(mug)
    assert not os.path.exists(log_path)


def _removed(reason):
    """Whether a status ``reason`` says the mug's removal took the answer."""
    return reason.startswith("removed from the scene: ") and reason.endswith("went with edit 1 (remove 'mug')")


def test_move_target_moves_the_last_target(own_cache):
    folder, _, cache = own_cache
    with _node(folder, cache) as (client, node):
        _ready(client, node)
        before = client.ask("book")[1]
        publisher = client.node.create_publisher(TransformStamped, "/pairgs/move_target", 10)
        assert client.spin_until(lambda: publisher.get_subscription_count() > 0, 10)
        move = TransformStamped()
        move.header.frame_id = "elsewhere"
        move.transform.translation.x, move.transform.rotation.w = 0.25, 1.0
        publisher.publish(move)
        assert client.spin_until(lambda: client.answers[-1].get("edit") == "move", 10)
        assert "move_target is in frame 'elsewhere'; give it in 'pairgs_scene'" in client.answers[-1]["error"]
        move.header.frame_id = "pairgs_scene"
        publisher.publish(move)
        assert client.spin_until(lambda: client.answers[-1].get("moved"), 10)
        assert client.answers[-1]["moved"] == client.status["edits"]["moved"] > 0
        after = client.ask("book")[1]
        np.testing.assert_allclose(np.sort(after, axis=0), np.sort(before + [0.25, 0, 0], axis=0), atol=1e-5)


def test_an_edit_made_while_rebuilding_stays(own_cache):
    folder, toy, cache = own_cache
    with _node(folder, cache) as (client, node):
        _ready(client, node)
        selected = client.ask("book")[0]["selected"]
        assert client.trigger("rebuild")[0]
        # Made while the model builds: the rebuilt scene reads the log once built (or, when the edit
        # comes after that, takes the served scene's edits).
        assert client.trigger("remove_target")[0]
        assert client.spin_until(lambda: client.status.get("rebuilding") is False, 120)
        assert client.status["cache_hit"] is False and client.status["gaussians"] == len(toy.scene) - selected
        assert client.ask("book")[0]["match"] is False
