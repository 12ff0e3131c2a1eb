import numpy as np
import pytest
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from msg_adapters.pointcloud import pointcloud2_to_xyz, unpack_rgb, xyz_to_pointcloud2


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
