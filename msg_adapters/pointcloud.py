"""PointCloud2 in the layouts grasp generators read as raw float32 arrays.

``xyz`` layout: fields x, y, z float32 at offsets 0/4/8, point_step 12, height 1, little-endian,
dense. ``xyzrgb`` adds ``rgb`` at offset 12 (point_step 16): 0x00RRGGBB packed into the bits of a
float32, as PCL and RViz expect. ``xyz + normals`` adds ``normal_x, normal_y, normal_z`` at
offsets 12/16/20 (point_step 24), PCL's PointNormal names. Colours, normals and a UINT32
``label`` (PCL's name, as in PointXYZRGBL) may come together, in that order after x, y, z.
"""

from __future__ import annotations

from typing import List, Optional, Sequence

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

_FLOAT32 = PointField.FLOAT32
_NUMPY_OF = {PointField.INT8: "i1", PointField.UINT8: "u1", PointField.INT16: "i2", PointField.UINT16: "u2",
             PointField.INT32: "i4", PointField.UINT32: "u4", PointField.FLOAT32: "f4", PointField.FLOAT64: "f8"}
NORMAL_FIELDS = ("normal_x", "normal_y", "normal_z")


def pack_rgb(colors: np.ndarray) -> np.ndarray:
    """(N, 3) RGB in [0, 1] -> (N,) float32 whose bits are 0x00RRGGBB."""
    rgb = np.clip(np.round(np.asarray(colors, dtype=np.float64) * 255), 0, 255).astype(np.uint32)
    return ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)


def _fields(names: Sequence[str]) -> List[PointField]:
    """4-byte fields in turn: FLOAT32, but ``label`` UINT32."""
    return [PointField(name=name, offset=4 * i, datatype=PointField.UINT32 if name == "label" else _FLOAT32, count=1)
            for i, name in enumerate(names)]


def xyz_to_pointcloud2(points: np.ndarray, header: Optional[Header] = None, colors: Optional[np.ndarray] = None,
                       normals: Optional[np.ndarray] = None, labels: Optional[np.ndarray] = None) -> PointCloud2:
    """(N, 3) points, with optional (N, 3) RGB in [0, 1], (N, 3) normals and (N,) non-negative
    integer labels, -> an unorganised PointCloud2 (``xyz``, ``xyzrgb``, ``xyz + normals``, or
    those fields with ``label`` after them)."""
    points = np.asarray(points, dtype="<f4").reshape(-1, 3)
    names = ["x", "y", "z"]
    columns = [points]
    if colors is not None:
        names.append("rgb")
        columns.append(pack_rgb(np.asarray(colors).reshape(-1, 3))[:, None])
    if normals is not None:
        names += NORMAL_FIELDS
        columns.append(np.asarray(normals, dtype="<f4").reshape(-1, 3))
    if labels is not None:
        names.append("label")
        columns.append(np.asarray(labels, dtype="<u4").reshape(-1, 1).view("<f4"))  # its bits, as rgb's
    data = np.ascontiguousarray(np.concatenate(columns, axis=1) if len(columns) > 1 else points, dtype="<f4")
    step = 4 * data.shape[1]
    message = PointCloud2(header=header or Header(), height=1, width=len(points), fields=_fields(names),
                          is_bigendian=False, point_step=step, row_step=step * len(points), is_dense=True)
    message.data = data.tobytes()
    return message


def _field_records(message: PointCloud2, names: Sequence[str]) -> np.ndarray:
    by_name = {field.name: field for field in message.fields}
    for name in names:
        if name not in by_name or by_name[name].datatype != _FLOAT32:
            raise ValueError(f"PointCloud2 has no FLOAT32 field {name!r}")
    order = ">" if message.is_bigendian else "<"
    dtype = np.dtype({"names": list(names), "formats": [order + "f4"] * len(names),
                      "offsets": [by_name[n].offset for n in names], "itemsize": message.point_step})
    records = np.frombuffer(bytes(message.data), dtype=dtype, count=message.width * message.height)
    return np.stack([records[n] for n in names], axis=1).astype(np.float32).reshape(-1, len(names))


def pointcloud2_to_xyz(message: PointCloud2) -> np.ndarray:
    """(N, 3) float32 x, y, z of any PointCloud2 whose x, y and z are FLOAT32 fields."""
    return _field_records(message, "xyz")


def pointcloud2_to_normals(message: PointCloud2) -> np.ndarray:
    """(N, 3) float32 normal_x, normal_y, normal_z of a cloud that has them."""
    return _field_records(message, NORMAL_FIELDS)


def pointcloud2_to_labels(message: PointCloud2) -> np.ndarray:
    """(N,) uint32 ``label`` of a cloud that has one."""
    field = next((f for f in message.fields if f.name == "label"), None)
    if field is None or field.datatype != PointField.UINT32:
        raise ValueError("PointCloud2 has no UINT32 field 'label'")
    dtype = np.dtype({"names": ["label"], "formats": ["<u4"], "offsets": [field.offset],
                      "itemsize": message.point_step})
    return np.frombuffer(bytes(message.data), dtype=dtype, count=message.width * message.height)["label"].copy()


def unpack_rgb(message: PointCloud2) -> np.ndarray:
    """(N, 3) uint8 colours of an ``xyzrgb`` cloud."""
    field = next((f for f in message.fields if f.name == "rgb"), None)
    if field is None:
        raise ValueError("PointCloud2 has no 'rgb' field")
    dtype = np.dtype({"names": ["rgb"], "formats": ["<u4"], "offsets": [field.offset],
                      "itemsize": message.point_step})
    packed = np.frombuffer(bytes(message.data), dtype=dtype, count=message.width * message.height)["rgb"]
    return np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1).astype(np.uint8)
