"""The node's outputs, in one table: what each publishes for an answer and for ``~/clear``.

Configure creates a lifecycle publisher for each entry, an answer publishes every entry that is
switched on, ``~/clear`` publishes every entry's empty message, the ``publish_*`` parameters
are declared from the entries that have a switch, and a docs test checks that docs/ros.md lists
every topic. Adding an output is one entry here and the code that makes its message.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, Mapping, Optional

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from msg_adapters import pose_stamped, selection_markers, xyz_to_pointcloud2


@dataclass(frozen=True)
class Output:
    """One published topic.

    Attributes
    ----------
    topic : name under the node's namespace (``~/topic``)
    message : the ROS message class
    make : callable(answer, header) -> message, for an Answer (pairgs_ros.answer.Answer) or a
        CombinedAnswer (:mod:`.combined`)
    empty : callable(header) -> message, the "nothing to grasp" message ``~/clear`` publishes
    switch : the boolean parameter that turns the topic on, or None for one always published
    default : the switch's default
    what : one line saying what the topic carries (the switch's description)
    """

    topic: str
    message: type
    make: Callable[[Any, Header], Any]
    empty: Callable[[Header], Any]
    switch: Optional[str] = None
    default: bool = True
    what: str = ""


_NONE = np.zeros((0, 3), np.float32)
_NO_LABELS = np.zeros(0, np.uint32)


def _markers(answer, header: Header) -> MarkerArray:
    pose = answer.pose
    label = ", ".join(f"{part.request.text} ({part.result.score:.2f})" if part.result.nodes
                      else f"{part.request.text}: no match" for part in getattr(answer, "answers", [answer]))
    box = (pose.box_centre, pose.box_size, pose.quaternion) if pose is not None else None
    return selection_markers(header.frame_id, label, header.stamp, box=box)


def _pose(answer, header: Header) -> PoseStamped:
    pose = answer.pose
    return pose_stamped(header) if pose is None else pose_stamped(header, pose.centroid, pose.quaternion)


OUTPUTS = (
    Output("target", PointCloud2, lambda answer, header: xyz_to_pointcloud2(answer.target_points, header),
           lambda header: xyz_to_pointcloud2(_NONE, header)),
    Output("target_pose", PoseStamped, _pose, pose_stamped),
    Output("target_normals", PointCloud2,
           lambda answer, header: xyz_to_pointcloud2(answer.target_points, header, normals=answer.target_normals()),
           lambda header: xyz_to_pointcloud2(_NONE, header, normals=_NONE),
           switch="publish_normals", default=False, what="x, y, z and normal_x/y/z"),
    Output("target_colored", PointCloud2,
           lambda answer, header: xyz_to_pointcloud2(answer.target_points, header, colors=answer.target_colors()),
           lambda header: xyz_to_pointcloud2(_NONE, header, colors=_NONE),
           switch="publish_colored", default=False, what="the target with packed rgb"),
    Output("target_labeled", PointCloud2,
           lambda answer, header: xyz_to_pointcloud2(answer.target_points, header, colors=answer.target_colors(),
                                                     normals=answer.target_normals(), labels=answer.target_instances),
           lambda header: xyz_to_pointcloud2(_NONE, header, colors=_NONE, normals=_NONE, labels=_NO_LABELS),
           switch="publish_labeled", default=False,
           what="the target with packed rgb, normals and each point's instance label"),
    Output("background", PointCloud2, lambda answer, header: xyz_to_pointcloud2(answer.background_points, header),
           lambda header: xyz_to_pointcloud2(_NONE, header),
           switch="publish_background", default=True, what="the other Gaussians"),
    Output("markers", MarkerArray, _markers, lambda header: selection_markers(header.frame_id, "", header.stamp)),
)


def switches() -> Dict[str, Output]:
    """The outputs that a parameter turns on or off, by the parameter's name."""
    return {output.switch: output for output in OUTPUTS if output.switch is not None}


def create_publishers(node, qos) -> Dict[str, Any]:
    """A lifecycle publisher on ``~/topic`` for every output, by topic."""
    return {output.topic: node.create_lifecycle_publisher(output.message, f"~/{output.topic}", qos)
            for output in OUTPUTS}


def publish_answer(publishers: Mapping[str, Any], answer, header: Header, switched_on: Mapping[str, bool]) -> None:
    """Publish ``answer`` on every output whose switch (in ``switched_on``) is on, in table order."""
    for output in OUTPUTS:
        if output.switch is None or switched_on[output.switch]:
            publishers[output.topic].publish(output.make(answer, header))


def publish_empty(publishers: Mapping[str, Any], header: Header) -> None:
    """Publish every output's empty message (switched on or not: a stale answer is cleared)."""
    for output in OUTPUTS:
        publishers[output.topic].publish(output.empty(header))
