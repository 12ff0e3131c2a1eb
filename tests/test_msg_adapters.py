import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

from msg_adapters import diagnostic_array, pose_stamped, selection_markers
from msg_adapters.pointcloud import (pointcloud2_to_labels, pointcloud2_to_normals, pointcloud2_to_xyz, unpack_rgb,
                                     xyz_to_pointcloud2)


def test_xyz_layout_is_raw_float32():
    points = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    message = xyz_to_pointcloud2(points, Header(frame_id="map"))
    assert [(f.name, f.offset, f.datatype, f.count) for f in message.fields] == [
        ("x", 0, PointField.FLOAT32, 1), ("y", 4, PointField.FLOAT32, 1), ("z", 8, PointField.FLOAT32, 1)]
    assert (message.height, message.width, message.point_step, message.row_step) == (1, 50, 12, 600)
    assert not message.is_bigendian and message.is_dense and message.header.frame_id == "map"
    np.testing.assert_array_equal(np.frombuffer(bytes(message.data), "<f4").reshape(-1, 3), points)
    np.testing.assert_array_equal(pointcloud2_to_xyz(message), points)


def test_colored_round_trip():
    points = np.arange(12, dtype=np.float32).reshape(4, 3)
    colors = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0.5]])
    message = xyz_to_pointcloud2(points, colors=colors)
    assert message.point_step == 16 and message.fields[3].name == "rgb" and message.fields[3].offset == 12
    np.testing.assert_array_equal(pointcloud2_to_xyz(message), points)
    assert unpack_rgb(message).tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255], [128, 128, 128]]


def test_reads_foreign_layouts():
    # x, y, z at other offsets with padding and an intensity field, as drivers publish.
    dtype = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": ["<f4"] * 4,
                      "offsets": [0, 4, 8, 16], "itemsize": 32})
    records = np.zeros(3, dtype=dtype)
    records["x"], records["y"], records["z"] = [1, 2, 3], [4, 5, 6], [7, 8, 9]
    fields = [PointField(name=n, offset=o, datatype=PointField.FLOAT32, count=1)
              for n, o in zip(dtype.names, [0, 4, 8, 16])]
    message = PointCloud2(height=1, width=3, fields=fields, point_step=32, row_step=96)
    message.data = records.tobytes()
    assert pointcloud2_to_xyz(message).tolist() == [[1, 4, 7], [2, 5, 8], [3, 6, 9]]
    message.fields = fields[:2]
    with pytest.raises(ValueError, match="'z'"):
        pointcloud2_to_xyz(message)


def test_empty_cloud():
    message = xyz_to_pointcloud2(np.zeros((0, 3)))
    assert message.width == 0 and pointcloud2_to_xyz(message).shape == (0, 3)


def test_normals_layout():
    points = np.arange(6, dtype=np.float32).reshape(2, 3)
    normals = np.array([[0, 0, 1], [1, 0, 0]], np.float32)
    message = xyz_to_pointcloud2(points, normals=normals)
    names = ["x", "y", "z", "normal_x", "normal_y", "normal_z"]
    assert [(f.name, f.offset, f.datatype) for f in message.fields] == [(n, 4 * i, PointField.FLOAT32)
                                                                       for i, n in enumerate(names)]
    assert (message.point_step, message.row_step) == (24, 48)
    raw = np.frombuffer(bytes(message.data), "<f4").reshape(-1, 6)
    np.testing.assert_array_equal(raw[:, :3], points)
    np.testing.assert_array_equal(pointcloud2_to_normals(message), normals)


def test_colours_normals_and_labels_in_one_cloud():
    points = np.arange(6, dtype=np.float32).reshape(2, 3)
    normals = np.array([[0, 0, 1], [1, 0, 0]], np.float32)
    colors = np.array([[1.0, 0.0, 0.0], [0.0, 0.5, 1.0]])
    message = xyz_to_pointcloud2(points, colors=colors, normals=normals, labels=[0, 7])
    assert [(f.name, f.offset, f.datatype) for f in message.fields] == [
        ("x", 0, PointField.FLOAT32), ("y", 4, PointField.FLOAT32), ("z", 8, PointField.FLOAT32),
        ("rgb", 12, PointField.FLOAT32), ("normal_x", 16, PointField.FLOAT32), ("normal_y", 20, PointField.FLOAT32),
        ("normal_z", 24, PointField.FLOAT32), ("label", 28, PointField.UINT32)]
    assert (message.point_step, message.row_step) == (32, 64)
    np.testing.assert_array_equal(pointcloud2_to_xyz(message), points)
    np.testing.assert_array_equal(pointcloud2_to_normals(message), normals)
    np.testing.assert_array_equal(unpack_rgb(message), [[255, 0, 0], [0, 128, 255]])
    np.testing.assert_array_equal(pointcloud2_to_labels(message), [0, 7])
    with pytest.raises(ValueError, match="no UINT32 field 'label'"):
        pointcloud2_to_labels(xyz_to_pointcloud2(points))


def test_pose_and_no_target_pose():
    pose = pose_stamped(Header(frame_id="map"), [1, 2, 3], [0, 0, 0.6, 0.8]).pose
    assert (pose.position.x, pose.position.z, pose.orientation.z, pose.orientation.w) == (1, 3, 0.6, 0.8)
    empty = pose_stamped(Header(frame_id="map")).pose.orientation
    assert (empty.x, empty.y, empty.z, empty.w) == (0, 0, 0, 0)


def test_oriented_box_marker():
    quaternion = Rotation.from_euler("x", 90, degrees=True).as_quat()  # the box's y axis becomes z
    markers = selection_markers("map", "mug (0.91)", box=([0, 0, 1], [0.3, 0.2, 0.1], quaternion)).markers
    assert [m.action for m in markers] == [Marker.DELETEALL, Marker.ADD, Marker.ADD]
    box, label = markers[1], markers[2]
    assert box.type == Marker.CUBE and (box.scale.x, box.scale.y, box.scale.z) == (0.3, 0.2, 0.1)
    np.testing.assert_allclose([box.pose.orientation.x, box.pose.orientation.w], quaternion[[0, 3]])
    assert label.text == "mug (0.91)" and label.pose.position.z > 1 + 0.1  # above the box's height of 0.2
    assert [m.action for m in selection_markers("map", "").markers] == [Marker.DELETEALL]


def test_diagnostic_array():
    array = diagnostic_array("pairgs: /pairgs", "warn", "building", {"gaussians": 10, "cache hit": None})
    status = array.status[0]
    assert status.level == DiagnosticStatus.WARN and status.message == "building"
    assert [(v.key, v.value) for v in status.values] == [("gaussians", "10"), ("cache hit", "")]
