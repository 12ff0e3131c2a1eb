"""PointCloud2 in the layout grasp generators read as raw float32 (N, 3).

``xyz`` layout: fields x, y, z float32 at offsets 0/4/8, point_step 12, height 1, little-endian,
dense. ``xyzrgb`` layout adds ``rgb`` at offset 12 (point_step 16): 0x00RRGGBB packed into the
bits of a float32, as PCL and RViz expect.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

_FLOAT32 = PointField.FLOAT32
_NUMPY_OF = {PointField.INT8: "i1", PointField.UINT8: "u1", PointField.INT16: "i2", PointField.UINT16: "u2",
             PointField.INT32: "i4", PointField.UINT32: "u4", PointField.FLOAT32: "f4", PointField.FLOAT64: "f8"}


def pack_rgb(colors: np.ndarray) -> np.ndarray:
    """(N, 3) RGB in [0, 1] -> (N,) float32 whose bits are 0x00RRGGBB."""
    rgb = np.clip(np.round(np.asarray(colors, dtype=np.float64) * 255), 0, 255).astype(np.uint32)
    return ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)


def xyz_to_pointcloud2(points: np.ndarray, header: Optional[Header] = None,
                       colors: Optional[np.ndarray] = None) -> PointCloud2:
    """(N, 3) points (and optional (N, 3) RGB in [0, 1]) -> an unorganised PointCloud2."""
    points = np.asarray(points, dtype="<f4").reshape(-1, 3)
    fields = [PointField(name=name, offset=4 * i, datatype=_FLOAT32, count=1) for i, name in enumerate("xyz")]
    if colors is None:
        data = np.ascontiguousarray(points)
    else:
        fields.append(PointField(name="rgb", offset=12, datatype=_FLOAT32, count=1))
        data = np.empty((len(points), 4), dtype="<f4")
        data[:, :3] = points
        data[:, 3] = pack_rgb(np.asarray(colors).reshape(-1, 3))
    step = 4 * data.shape[1]
    message = PointCloud2(header=header or Header(), height=1, width=len(points), fields=fields,
                          is_bigendian=False, point_step=step, row_step=step * len(points), is_dense=True)
    message.data = data.tobytes()
    return message


def pointcloud2_to_xyz(message: PointCloud2) -> np.ndarray:
    """(N, 3) float32 x, y, z of any PointCloud2 whose x, y and z are FLOAT32 fields."""
    offsets = {}
    for field in message.fields:
        offsets[field.name] = field
    for name in "xyz":
        if name not in offsets or offsets[name].datatype != _FLOAT32:
            raise ValueError(f"PointCloud2 has no FLOAT32 field {name!r}")
    order = ">" if message.is_bigendian else "<"
    dtype = np.dtype({"names": list("xyz"), "formats": [order + "f4"] * 3,
                      "offsets": [offsets[n].offset for n in "xyz"], "itemsize": message.point_step})
    count = message.width * message.height
    records = np.frombuffer(bytes(message.data), dtype=dtype, count=count)
    return np.stack([records[n] for n in "xyz"], axis=1).astype(np.float32)


def unpack_rgb(message: PointCloud2) -> np.ndarray:
    """(N, 3) uint8 colours of an ``xyzrgb`` cloud."""
    field = next((f for f in message.fields if f.name == "rgb"), None)
    if field is None:
        raise ValueError("PointCloud2 has no 'rgb' field")
    dtype = np.dtype({"names": ["rgb"], "formats": ["<u4"], "offsets": [field.offset],
                      "itemsize": message.point_step})
    packed = np.frombuffer(bytes(message.data), dtype=dtype, count=message.width * message.height)["rgb"]
    return np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1).astype(np.uint8)
