"""The node across processes (autostart, from a cached model): outputs, services, diagnostics,
run-time parameters and their descriptors, superseded queries. Real rclpy, its own
ROS_DOMAIN_ID, localhost only."""

import math

import numpy as np
import pytest
from conftest import ROOT
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from node_process import client_and_node, stop_node
from rcl_interfaces.srv import DescribeParameters
from rclpy.qos import qos_profile_sensor_data
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker

from msg_adapters import pointcloud2_to_labels, pointcloud2_to_normals, pointcloud2_to_xyz
from pairgs_ros.completion import complete
from pairgs_ros.ros.client import QueryClient
from pairgs_ros.ros.outputs import OUTPUTS
from pairgs_ros.ros.qos import latched_qos
from pairgs_ros.synthetic.toy import TOY_OBJECTS
from pairgs_ros.target import quat_matrices
from pairgs_ros.transform import Sim3

SIM3 = {"scale": 2.0, "rotation": [0.0, 0.0, float(np.sin(np.pi / 4)), float(np.cos(np.pi / 4))],
        "translation": [1.0, -2.0, 0.5]}


def _rss_mb(pid):
    with open(f"/proc/{pid}/status") as handle:
        return next(int(line.split()[1]) for line in handle if line.startswith("VmRSS")) / 1024


class Outputs:
    """The latest message of each output topic, received by the client's node (latched: also
    those published before it subscribed)."""

    def __init__(self, client):
        self.messages = {}
        for output in OUTPUTS:
            client.node.create_subscription(output.message, f"/pairgs/{output.topic}",
                                            lambda m, t=output.topic: self.messages.__setitem__(t, m), latched_qos())
        self.diagnostics = []
        client.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)

    def stamped(self, topic, stamp):
        message = self.messages.get(topic)
        if message is None:
            return None
        header = message.header if hasattr(message, "header") else message.markers[0].header
        return message if (header.stamp.sec, header.stamp.nanosec) == tuple(stamp) else None


@pytest.fixture(scope="module")
def running(toy_model):
    folder, toy, cache, model = toy_model
    with client_and_node("--params-file", str(ROOT / "params" / "pairgs.yaml"),
                         "-p", f"scene_dir:={folder}", "-p", f"cache_dir:={cache}", "-p", "publish_colored:=true",
                         "-p", "publish_normals:=true", "-p", "publish_labeled:=true", "-p", "frame_id:=robot_base",
                         "-p", f"scene_scale:={SIM3['scale']}", "-p", f"scene_rotation:={SIM3['rotation']}",
                         "-p", f"scene_translation:={SIM3['translation']}") as (client, node):
        outputs = Outputs(client)
        ready = client.spin_until(lambda: node.poll() is not None or (
            client.status is not None and client.status.get("state") in ("ready", "error")), 120)
        assert ready and node.poll() is None, f"node did not start: {stop_node(node)}"
        client.wait_ready(10)
        yield client, outputs, node, folder, toy, model, client.domain_id


def _field_layout(message):
    return [(f.name, f.offset, f.datatype, f.count) for f in message.fields]


def _gaussians_of(points, toy):
    """Indices of the scene Gaussians at ``points`` (frame coordinates)."""
    _, index = cKDTree(Sim3(**SIM3).apply(toy.scene.means)).query(points, k=1)
    return index


def test_ready_from_cache(running):
    client, *_ = running
    status = client.status
    assert status["state"] == "ready" and status["lifecycle"] == "active" and status["cache_hit"] is True
    assert status["gaussians"] == 15000 and status["nodes"] > 0 and status["build_s"] > 0
    assert status["queries_answered"] == 0 and not client.targets  # the warm-up answer at load is not published


def test_target_layout_and_points(running):
    client, _, _, _, toy, model, _ = running
    last, points, latency = client.ask("red ball")
    message = client.target
    assert _field_layout(message) == [("x", 0, PointField.FLOAT32, 1), ("y", 4, PointField.FLOAT32, 1),
                                      ("z", 8, PointField.FLOAT32, 1)]
    assert (message.height, message.point_step, message.is_bigendian) == (1, 12, False)
    assert message.width == len(points) == last["points"] > 0 and message.row_step == 12 * message.width
    assert message.header.frame_id == "robot_base"
    raw = np.frombuffer(bytes(message.data), dtype="<f4").reshape(-1, 3)  # what GraspGen-style consumers do
    np.testing.assert_array_equal(raw, points)
    indices = complete(model.completion, model.tree, last["nodes"], toy.scene.opacities).indices  # target_complete
    indices = indices[model.gaussian_weight[indices] > 0]  # target_drop_unseen (on by default)
    expected = Sim3(**SIM3).apply(toy.scene.means[indices])
    np.testing.assert_allclose(np.sort(raw, axis=0), np.sort(expected, axis=0), atol=1e-5)
    assert latency > 0 and last["latency_ms"] > 0 and len(last["alternatives"]) == 5


def test_colored_and_background(running):
    client, outputs, _, _, toy, _, _ = running
    last, points, _ = client.ask("book")
    assert client.spin_until(lambda: outputs.stamped("target_colored", last["stamp"]) is not None
                             and outputs.stamped("background", last["stamp"]) is not None, 10)
    colored, background = outputs.stamped("target_colored", last["stamp"]), outputs.stamped("background", last["stamp"])
    assert _field_layout(colored)[3] == ("rgb", 12, PointField.FLOAT32, 1) and colored.point_step == 16
    assert background.width + last["selected"] == len(toy.scene)


def test_normals_layout_and_orientation(running):
    client, outputs, _, _, toy, model, _ = running
    last, points, _ = client.ask("red ball")
    assert client.spin_until(lambda: outputs.stamped("target_normals", last["stamp"]) is not None, 10)
    message = outputs.stamped("target_normals", last["stamp"])
    names = ["x", "y", "z", "normal_x", "normal_y", "normal_z"]
    assert _field_layout(message) == [(name, 4 * i, PointField.FLOAT32, 1) for i, name in enumerate(names)]
    assert (message.point_step, message.row_step, message.width) == (24, 24 * len(points), len(points))
    np.testing.assert_array_equal(pointcloud2_to_xyz(message), points)
    normals = pointcloud2_to_normals(message)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    # Each is its Gaussian's shortest axis (rotated into the frame) ...
    index = _gaussians_of(points, toy)
    rotation = Sim3(**SIM3).matrix / SIM3["scale"]
    axes = np.take_along_axis(quat_matrices(toy.scene.quats[index]),
                              np.argmin(toy.scene.log_scales[index], axis=1)[:, None, None], axis=2)[:, :, 0]
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", normals, axes @ rotation.T)), 1.0, atol=1e-4)
    # ... facing the cameras that saw it, which on the balls' upper halves (cameras look down on
    # the table) is outwards.
    views = Sim3(**SIM3).apply(model.view_centres[index])
    assert (np.einsum("ij,ij->i", normals, views - points) > 0).all()
    centres = Sim3(**SIM3).apply(np.array([c for name, _, _, c, _ in TOY_OBJECTS if name == "red ball"]))
    nearest = centres[np.argmin(np.linalg.norm(points[:, None] - centres[None], axis=2), axis=1)]
    outwards = (points - nearest) / np.linalg.norm(points - nearest, axis=1, keepdims=True)
    up = Sim3(**SIM3).matrix[:, 2] / SIM3["scale"]  # the scene's z in the frame
    upper = np.array([toy.names[label] == "red ball" for label in toy.labels[index]]) & (outwards @ up > 0.2)
    assert upper.sum() > 50 and (np.einsum("ij,ij->i", normals, outwards)[upper] > 0.9).all()


def test_plural_and_several_texts_label_each_instance(running):
    client, outputs, _, _, toy, _, _ = running

    def labeled(query):
        last, points, _ = client.ask(query)
        assert client.spin_until(lambda: outputs.stamped("target_labeled", last["stamp"]) is not None, 10)
        cloud = outputs.stamped("target_labeled", last["stamp"])
        np.testing.assert_array_equal(pointcloud2_to_xyz(cloud), points)
        labels = pointcloud2_to_labels(cloud)
        # per label the objects' own Gaussians (completion adds a few of the table's, label 0, where
        # an object stands on it)
        objects = [np.bincount(toy.labels[_gaussians_of(points[labels == i], toy)], minlength=len(toy.names))[1:]
                   for i in np.unique(labels)]
        assert all(counts.max() > 0.9 * counts.sum() for counts in objects)  # one object per label
        return last, [toy.names[1 + int(np.argmax(c))] for c in objects], [1 + int(np.argmax(c)) for c in objects]

    last, names, objects = labeled({"text": "red balls", "id": "plural"})
    assert len(last["nodes"]) == 2 and names == ["red ball", "red ball"] and len(set(objects)) == 2
    last, names, _ = labeled({"texts": ["red balls", "book"], "id": "both"})
    assert last["texts"] == ["red balls", "book"] and names == ["red ball", "red ball", "book"]
    assert [answer["labels"] for answer in last["answers"]] == [[0, 1], [2]]
    assert last["points"] == sum(answer["points"] for answer in last["answers"])


def test_pose_and_oriented_box(running):
    client, outputs, *_ = running
    last, points, _ = client.ask("book")
    assert client.spin_until(lambda: outputs.stamped("target_pose", last["stamp"]) is not None
                             and outputs.stamped("markers", last["stamp"]) is not None, 10)
    pose = outputs.stamped("target_pose", last["stamp"]).pose
    assert outputs.messages["target_pose"].header.frame_id == "robot_base"
    centroid = np.array([pose.position.x, pose.position.y, pose.position.z])
    np.testing.assert_allclose(centroid, points.astype(np.float64).mean(axis=0), atol=1e-5)
    quaternion = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    axes = Rotation.from_quat(quaternion).as_matrix()
    centred = points - centroid
    spread = axes.T @ (centred.T @ centred) @ axes  # diagonal, largest variance first, in the pose's axes
    assert np.abs(spread - np.diag(np.diag(spread))).max() < 1e-6 * spread.max()
    assert spread[0, 0] >= spread[1, 1] >= spread[2, 2] and np.linalg.det(axes) > 0.999
    box = next(m for m in outputs.stamped("markers", last["stamp"]).markers if m.type == Marker.CUBE)
    np.testing.assert_allclose([box.pose.orientation.x, box.pose.orientation.y, box.pose.orientation.z,
                                box.pose.orientation.w], quaternion)
    local = centred @ axes  # the book is a flat box: its thinnest extent is along the pose's z
    np.testing.assert_allclose([box.scale.x, box.scale.y, box.scale.z],
                               np.maximum(local.max(axis=0) - local.min(axis=0), 1e-3), rtol=1e-5)
    assert box.scale.z < box.scale.y < box.scale.x


def test_late_subscriber_gets_the_last_answer(running):
    client, _, _, _, _, _, domain = running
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
    client, _, node, *_ = running
    last, points, latency = client.ask(query)
    assert message in last["error"] and len(points) == 0
    assert node.poll() is None and client.status["state"] == "ready"


def test_json_query_and_min_score(running):
    client, *_ = running
    last, points, _ = client.ask({"text": "red balls", "mode": "plural"})
    assert last["mode"] == "plural" and len(last["nodes"]) >= 2
    last, points, _ = client.ask({"text": "a purple elephant", "min_score": 0.99})
    assert last["nodes"] == [] and len(points) == 0


def test_parameters_set_at_run_time(running):
    client, *_ = running
    full = client.ask("green mug")[0]["points"]
    assert client.set_parameters({"target_max_points": 40, "frame_id": "gripper"}) == {}
    last, points, _ = client.ask("green mug")
    assert last["points"] == len(points) == 40 < full and last["dropped"]["max_points"] == full - 40
    assert client.target.header.frame_id == "gripper"
    rejected = client.set_parameters({"target_voxel": -0.5})  # rclpy checks the descriptor's range
    assert "target_voxel out of range Min: 0.0, Max: inf, value: -0.5" in rejected["target_voxel"]
    rejected = client.set_parameters({"scene_scale": 0.0})  # in the range, but the bound is open
    assert "scene_scale=0.0: expected a number > 0" in rejected["scene_scale"]
    assert "read-only parameter: k" in client.set_parameters({"k": 5})["k"]
    assert "non-zero quaternion" in client.set_parameters({"scene_rotation": [0.0, 0.0, 0.0, 0.0]})["scene_rotation"]
    assert "Wrong parameter type" in client.set_parameters({"min_score": "high"})["min_score"]
    assert client.target.header.frame_id == "gripper"  # nothing changed by the rejected ones
    assert client.set_parameters({"target_max_points": 0, "frame_id": "robot_base"}) == {}
    assert client.ask("green mug")[0]["points"] == full


def test_clear_publishes_empty_clouds(running):
    client, outputs, *_ = running
    client.ask("red ball")
    assert client.trigger("clear") == (True, "published empty target and background clouds")
    assert client.spin_until(lambda: client.target.width == 0 and client.status["last_query"].get("cleared")
                             and outputs.messages["background"].width == 0
                             and outputs.messages["target_pose"].pose.orientation.w == 0.0, 10)


def test_rebuild_in_the_background(running):
    client, *_ = running
    seen = len(client.states)
    assert client.trigger("rebuild") == (True, "rebuild started; queries are answered from the current model")
    assert client.trigger("rebuild") == (False, "a build is already running")
    last, points, _ = client.ask("red ball", timeout=60)  # answered from the model being replaced
    assert len(points) > 0
    assert client.spin_until(lambda: client.status.get("rebuilding") is False, 120)
    stages = {stage for _, stage in client.states[seen:]}
    assert {"IN", "SP", "PA", "HC", "SR"} <= stages and client.status["state"] == "ready"
    assert client.status["cache_hit"] is False and client.ask("red ball")[0]["points"] == last["points"]


def test_diagnostics(running):
    client, outputs, *_ = running
    last, _, _ = client.ask("book")
    before = len(outputs.diagnostics)
    assert client.spin_until(lambda: len(outputs.diagnostics) >= before + 2, 10)  # 1 Hz
    status = outputs.diagnostics[-1].status[0]
    values = {pair.key: pair.value for pair in status.values}
    assert status.level == DiagnosticStatus.OK and status.message == "ready" and status.name == "pairgs: /pairgs"
    assert values["gaussians"] == "15000" and int(values["tree nodes"]) > 0 and float(values["build seconds"]) > 0
    assert values["cache hit"] in ("True", "False") and values["last query latency ms"] == str(last["latency_ms"])
    # Nothing was sent since the answer: the diagnostic counts what ~/status counts.
    for count in ("answered", "dropped", "refused"):
        assert int(values[f"queries {count}"]) == client.status[f"queries_{count}"], count
    assert int(values["queries answered"]) > 0


def test_id_and_stamp_match_an_answer_to_its_request(running):
    client, outputs, *_ = running
    sensor = []  # what MoveIt and the GraspGen wrapper subscribe with: answers from now on
    client.node.create_subscription(PointCloud2, "/pairgs/target", sensor.append, qos_profile_sensor_data)
    client.spin_until(lambda: False, 1.0)  # discovery
    last, points, _ = client.ask({"text": "green mug", "id": "req-42", "stamp": {"sec": 1234, "nanosec": 5678}})
    assert last["id"] == "req-42" and last["stamp"] == [1234, 5678] and len(points) > 0
    assert client.spin_until(lambda: all(outputs.stamped(o.topic, [1234, 5678]) is not None for o in OUTPUTS), 10)
    assert client.spin_until(lambda: any(m.header.stamp.sec == 1234 and m.width == len(points) for m in sensor), 10)
    other = client.ask({"text": "green mug", "id": "req-43"})[0]  # the same text, told apart by id and stamp
    assert other["id"] == "req-43" and other["stamp"] != [1234, 5678] and other["points"] == last["points"]


@pytest.mark.parametrize("query, error", [({"text": " ", "id": 9}, "query is empty"),
                                          ({"text": "book", "id": 9, "stamp": {"sec": 1}}, "query stamp must be")])
def test_a_failed_query_publishes_empty_outputs_with_its_stamp(running, query, error):
    client, outputs, *_ = running
    client.ask("red ball")
    stamp = {"sec": 77, "nanosec": 1}
    last, _, _ = client.ask({"stamp": stamp, **query})
    assert last["id"] == 9 and error in last["error"]
    stamp = last["stamp"]  # the request's own, or the node's time for a stamp that cannot be used
    assert (stamp == [77, 1]) == ("stamp" not in error)
    assert client.spin_until(lambda: all(outputs.stamped(o.topic, stamp) is not None for o in OUTPUTS), 10)
    assert outputs.messages["target"].width == outputs.messages["background"].width == 0


def test_a_burst_ends_with_every_request_accounted_for_by_id(running):
    """50 requests at once: each answered or superseded, counted, and reported by its id."""
    client, *_ = running
    counted = client.status["queries_answered"] + client.status["queries_dropped"]
    burst = [{"text": ["a book", "green mug", "red ball"][i % 3], "id": f"burst-{i}"} for i in range(50)]
    for query in burst:
        client.send(query)

    def outcomes():
        return {r["id"]: r["outcome"] for r in client.status["recent"] if str(r["id"]).startswith("burst-")}

    assert client.spin_until(lambda: len(outcomes()) == 50, 60), outcomes()
    assert outcomes()["burst-49"] == "answered"  # the newest is never replaced
    assert set(outcomes().values()) == {"answered", "superseded"}
    assert client.status["queries_answered"] + client.status["queries_dropped"] - counted == 50
    seen = [a for a in client.answers if str(a.get("id", "")).startswith("burst-")]
    for answer in seen:  # each notice is an answer or a supersession, never both
        assert ("superseded" in answer["error"]) if answer.get("superseded") else "error" not in answer


def test_use_sim_time_at_run_time(running):
    client, *_ = running
    assert client.set_parameters({"use_sim_time": True}) == {}
    try:
        assert client.ask("book")[0]["stamp"] == [0, 0]  # no /clock published: ROS time zero
    finally:
        assert client.set_parameters({"use_sim_time": False}) == {}
    assert client.ask("book")[0]["stamp"][0] > 0


def test_flood_keeps_the_node_alive_and_answering(running):
    client, _, node, *_ = running
    before, dropped = _rss_mb(node.pid), client.status["queries_dropped"]
    for sent in range(3000):  # as fast as this process publishes: far faster than answers
        client.send(f"red ball {sent % 7}")
        client.executor.spin_once(timeout_sec=0)
    last, points, _ = client.ask("a book", timeout=120)
    assert last["text"] == "a book" and len(points) > 0 and node.poll() is None
    assert client.status["queries_dropped"] > dropped
    assert _rss_mb(node.pid) - before < 100


def test_parameters_are_described_with_their_ranges(running):
    """What ``ros2 param describe /pairgs ...`` shows, through the DescribeParameters service."""
    client, *_ = running
    names = ["target_voxel", "feature_level", "scene_scale", "query_mode", "scene_dir", "frame_id"]
    described = {d.name: d for d in client.call("describe_parameters", DescribeParameters,
                                                DescribeParameters.Request(names=names)).descriptors}
    voxel, level, scale = described["target_voxel"].floating_point_range[0], \
        described["feature_level"].integer_range[0], described["scene_scale"].floating_point_range[0]
    assert (voxel.from_value, voxel.to_value, level.from_value, level.to_value) == (0.0, math.inf, 0, 3)
    assert scale.from_value == 0.0 and described["scene_scale"].additional_constraints == "a number > 0"
    assert described["query_mode"].additional_constraints == "one of: auto, best, plural"
    assert "voxel down-sampling" in described["target_voxel"].description
    assert described["scene_dir"].read_only and not described["frame_id"].read_only
