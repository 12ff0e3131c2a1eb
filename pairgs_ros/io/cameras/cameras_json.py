"""3DGS ``cameras.json``: the camera list the INRIA 3DGS training writes beside its splat."""

from __future__ import annotations

import json
import os
from typing import List, Sequence

import numpy as np

from ...errors import PairGSError, PathLike
from ..atomic import atomic_write_text
from ..jsonfile import read_json
from .camera import Camera, rigid


def read_cameras_json(path: PathLike) -> List[Camera]:
    """Cameras of a 3DGS ``cameras.json``: entries with ``img_name``, ``width``, ``height``,
    ``position`` (camera centre), ``rotation`` (3×3 camera-to-world), ``fx``, ``fy``; the
    principal point is the image centre."""
    path = os.fspath(path)
    entries = read_json(path)
    if not isinstance(entries, list) or not entries:
        raise PairGSError("expected a non-empty JSON list of cameras", path)
    cameras = []
    for index, entry in enumerate(entries):
        where = f"camera {index}"
        try:
            name = str(entry.get("img_name", entry.get("id", index)))
            where = f"camera {index} ({name!r})"
            rotation = np.asarray(entry["rotation"], dtype=np.float64)
            position = np.asarray(entry["position"], dtype=np.float64)
            width, height = entry["width"], entry["height"]
            fx, fy = float(entry["fx"]), float(entry["fy"])
        except KeyError as exc:
            raise PairGSError(f"{where}: missing field {exc.args[0]!r}", path) from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise PairGSError(f"{where}: malformed entry ({exc})", path) from None
        if rotation.shape != (3, 3) or position.shape != (3,):
            raise PairGSError(f"{where}: rotation must be 3x3 and position 3 numbers", path)
        if not (np.isfinite(rotation).all() and np.isfinite(position).all()):
            raise PairGSError(f"{where}: pose contains NaN or inf", path)
        if np.abs(rotation.T @ rotation - np.eye(3)).max() > 1e-4 or np.linalg.det(rotation) < 0:
            raise PairGSError(f"{where}: rotation is not orthonormal", path)
        try:
            cameras.append(Camera(world_to_camera=rigid(rotation.T, -rotation.T @ position),
                                  fx=fx, fy=fy, cx=width / 2.0, cy=height / 2.0, width=width,
                                  height=height, name=name))
        except PairGSError as exc:
            raise exc.with_path(path) from None
        except TypeError as exc:
            raise PairGSError(f"{where}: malformed entry ({exc})", path) from None
    return cameras


def write_cameras_json(cameras: Sequence[Camera], path: PathLike) -> None:
    """Write cameras in the 3DGS ``cameras.json`` layout (atomic). The layout has no principal
    point: readers put it at the image centre, so cameras with another one are refused."""
    entries = []
    for index, camera in enumerate(cameras):
        if abs(camera.cx - camera.width / 2) > 1e-6 or abs(camera.cy - camera.height / 2) > 1e-6:
            raise PairGSError(f"camera {camera.name!r}: cameras.json cannot store an off-centre "
                              "principal point", path)
        entries.append({"id": index, "img_name": camera.name, "width": camera.width,
                        "height": camera.height, "position": camera.center.tolist(),
                        "rotation": camera.rotation.T.tolist(), "fx": camera.fx, "fy": camera.fy})
    atomic_write_text(path, json.dumps(entries, indent=1) + "\n")
