"""The outputs table: every entry's messages, the consumers of the table (publishers, answers,
clear, parameters, docs), and a dry run adding an output. No ROS running."""

import numpy as np
import pytest
import yaml
from std_msgs.msg import Header, UInt32

from conftest import ROOT
from msg_adapters import pointcloud2_to_labels, pointcloud2_to_normals, pointcloud2_to_xyz, unpack_rgb
from pairgs_ros.query import QueryRequest
from pairgs_ros.ros import outputs
from pairgs_ros.ros.outputs import Output, create_publishers, publish_answer, publish_empty
from pairgs_ros.ros.parameters import QuerySettings, parameter_specs
from pairgs_ros.target import principal_pose

#: an output that does not exist: what adding one takes is this entry and its code
COUNT = Output("target_count", UInt32, lambda answer, header: UInt32(data=len(answer.target_points)),
               lambda header: UInt32(data=0), switch="publish_count", default=False, what="the number of target points")


class Recorder:
    def __init__(self, kind, topic):
        self.kind, self.topic, self.messages = kind, topic, []

    def publish(self, message):
        assert isinstance(message, self.kind), (self.topic, type(message))
        self.messages.append(message)


class Node:
    def create_lifecycle_publisher(self, kind, topic, qos):
        return Recorder(kind, topic)


class Answer:
    """What the outputs read of pairgs_ros.answer.Answer."""

    def __init__(self, n=50):
        rng = np.random.default_rng(0)
        self.target_points = rng.normal(size=(n, 3)).astype(np.float32)
        self.background_points = rng.normal(size=(7, 3)).astype(np.float32)
        self.request = QueryRequest("red ball")
        self.result = type("Result", (), {"nodes": [3], "score": 0.31})()
        self.pose = principal_pose(self.target_points)
        self.target_instances = np.arange(n, dtype=np.int32) % 2

    def target_normals(self):
        return np.tile(np.float32([0, 0, 1]), (len(self.target_points), 1))

    def target_colors(self):
        return np.full((len(self.target_points), 3), 0.5, np.float32)


def _settings(**switches):
    return QuerySettings.from_values({**{name: spec.default for name, spec in parameter_specs().items()}, **switches})


def missing_from_docs():
    """The outputs whose row in docs/ros.md's topic table (topic, type, and switch if any) is missing."""
    rows = [line for line in (ROOT / "docs" / "ros.md").read_text().splitlines() if line.startswith("| `~/")]
    missing = []
    for output in outputs.OUTPUTS:
        kind = f"`{output.message.__module__.split('.')[0]}/{output.message.__name__}`"
        row = next((row for row in rows if row.startswith(f"| `~/{output.topic}` | {kind} |")), "")
        if not row or (output.switch is not None and f"`{output.switch}`" not in row):
            missing.append(output.topic)
    return missing


def test_every_output_makes_its_message_and_its_empty():
    answer, header = Answer(), Header(frame_id="robot_base")
    for output in outputs.OUTPUTS:
        assert isinstance(output.make(answer, header), output.message), output.topic
        assert isinstance(output.empty(header), output.message), output.topic


def test_an_answer_publishes_the_outputs_switched_on_and_clear_publishes_every_empty():
    publishers = create_publishers(Node(), qos=None)
    assert {topic: p.topic for topic, p in publishers.items()} == {o.topic: f"~/{o.topic}" for o in outputs.OUTPUTS}
    publish_answer(publishers, Answer(), Header(), _settings().publish)
    published = {topic for topic, p in publishers.items() if p.messages}
    assert published == {"target", "target_pose", "background", "markers"}  # the defaults
    publish_answer(publishers, Answer(), Header(), _settings(publish_background=False, publish_normals=True).publish)
    assert len(publishers["background"].messages) == 1 and len(publishers["target_normals"].messages) == 1
    publish_empty(publishers, Header())
    assert publishers["target"].messages[-1].width == 0 and publishers["target_colored"].messages[-1].width == 0
    assert publishers["target_pose"].messages[-1].pose.orientation.w == 0.0  # the no-target pose


def test_the_labeled_cloud_has_colour_normals_and_the_instance_of_each_point():
    answer = Answer()
    cloud = next(o for o in outputs.OUTPUTS if o.topic == "target_labeled").make(answer, Header())
    np.testing.assert_array_equal(pointcloud2_to_xyz(cloud), answer.target_points)
    np.testing.assert_array_equal(pointcloud2_to_normals(cloud), answer.target_normals())
    np.testing.assert_array_equal(pointcloud2_to_labels(cloud), answer.target_instances)
    assert unpack_rgb(cloud).tolist()[0] == [128, 128, 128]


def test_docs_list_every_output():
    assert missing_from_docs() == []


def test_adding_an_output_is_one_entry(monkeypatch):
    """A dry run: one more entry in the table, and every consumer of the table picks it up."""
    monkeypatch.setattr(outputs, "OUTPUTS", outputs.OUTPUTS + (COUNT,))
    spec = parameter_specs()["publish_count"]  # its switch is a node parameter
    assert (spec.default, spec.runtime, spec.description) == (False, True,
                                                              "publish ~/target_count: the number of target points")
    publishers = create_publishers(Node(), qos=None)  # configure creates its publisher
    publish_answer(publishers, Answer(40), Header(), _settings().publish)
    assert publishers["target_count"].messages == []  # off by default
    publish_answer(publishers, Answer(40), Header(), _settings(publish_count=True).publish)
    assert [m.data for m in publishers["target_count"].messages] == [40]  # an answer publishes it
    publish_empty(publishers, Header())
    assert [m.data for m in publishers["target_count"].messages] == [40, 0]  # ~/clear empties it
    assert missing_from_docs() == ["target_count"]  # the docs test asks for its row,
    with open(ROOT / "params" / "pairgs.yaml") as handle:  # the params file test for its switch
        listed = set(yaml.safe_load(handle)["/**/pairgs"]["ros__parameters"])
    assert set(parameter_specs()) - listed == {"publish_count"}


@pytest.mark.parametrize("topic", [o.topic for o in outputs.OUTPUTS if o.switch is not None])
def test_a_switch_turns_its_output_off(topic):
    switch = next(o.switch for o in outputs.OUTPUTS if o.topic == topic)
    publishers = create_publishers(Node(), qos=None)
    publish_answer(publishers, Answer(), Header(), _settings(**{switch: False}).publish)
    publish_answer(publishers, Answer(), Header(), _settings(**{switch: True}).publish)
    assert len(publishers[topic].messages) == 1
