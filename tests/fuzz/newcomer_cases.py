"""More of the bad-input table: what a newcomer met on a real capture (folders where files
belong, outputs where they cannot go or would harm the scene); run by test_bad_cli_input.py."""

import json
import os
from pathlib import Path

import numpy as np

from fuzz.cases import Case
from fuzz.sandbox import FEATURES, PLY, Work


def _folder_named(relative: str):
    def make(w: Work) -> Path:
        path = w.scene / relative
        if path.exists():
            path.unlink()
        path.mkdir(parents=True)
        return path
    return make


def _view_folder(suffix: str):
    return lambda w: _folder_named(f"{FEATURES}/{w.views(suffix)[0].name}")(w)


def _out_folder(w: Work) -> None:
    w.model()
    (w.tmp / "out.ply").mkdir()


def _read_only_out(w: Work) -> None:
    # The suite may run as root, for whom every folder is writable: make the folder a file's child.
    w.model()
    (w.tmp / "a_file").write_text("x")


def _untouched_scene(w: Work, out: str) -> None:
    assert not any(name.endswith(".ply") for name in os.listdir(w.scene)), "a PLY was written into the scene"


def _cameras_elsewhere(w: Work) -> None:
    """Cameras of another frame: each moved on along its view past the Gaussians, which are then
    behind every camera."""
    cameras = w.cameras()
    for camera in cameras:
        forward = [row[2] for row in camera["rotation"]]  # camera-to-world: the third column
        camera["position"] = [p + 10.0 * f for p, f in zip(camera["position"], forward)]
    w.write("cameras.json", json.dumps(cameras))


def _plain_point_cloud(w: Work) -> None:
    """What a photogrammetry tool or 'pairgs ask --out' writes: x, y, z and colour, no Gaussians."""
    from plyfile import PlyData, PlyElement

    fields = [(name, "<f4") for name in "xyz"] + [(name, "u1") for name in ("red", "green", "blue")]
    records = np.zeros(10, dtype=fields)
    PlyData([PlyElement.describe(records, "vertex")]).write(str(w.scene / PLY))


CASES = [
    # folders where the scene's files belong
    Case("segments-file-is-a-folder", ["build", "{scene}"], 2, "error", "is a folder where a file belongs",
         _view_folder("_s.npy")),
    Case("features-file-is-a-folder", ["build", "{scene}"], 2, "error", "is a folder where a file belongs",
         _view_folder("_f.npy")),
    Case("meta-json-is-a-folder-build", ["build", "{scene}"], 2, "error", "meta.json: is a folder where a file belongs",
         _folder_named(f"{FEATURES}/meta.json")),
    Case("meta-json-is-a-folder-query", ["query", "{scene}", "red ball"], 2, "error",
         "meta.json: is a folder where a file belongs", _folder_named(f"{FEATURES}/meta.json")),
    # where query --out cannot go
    Case("query-out-is-a-folder", ["query", "{scene}", "red ball", "--out", "{tmp}/out.ply"], 2, "error",
         "out.ply: is a folder: give a file name", _out_folder),
    Case("query-out-under-a-file", ["query", "{scene}", "red ball", "--out", "{tmp}/a_file/t.ply"], 2, "error",
         "t.ply: cannot be written", _read_only_out),
    Case("query-png-under-a-file", ["query", "{scene}", "red ball", "--png", "{tmp}/a_file/t.png"], 2, "error",
         "t.png: cannot be written", _read_only_out),
    Case("query-out-into-the-scene", ["query", "{scene}", "red ball", "--out", "{scene}/selection.ply"], 2, "error",
         "inside the scene folder", Work.model, _untouched_scene),
    Case("query-out-into-point-cloud", ["query", "{scene}", "red ball", "--out", f"{{scene}}/{os.path.dirname(PLY)}/t.ply"],
         2, "error", "inside the scene folder", Work.model),
    # files that are not what their names say
    Case("ply-of-0-bytes", ["build", "{scene}"], 2, "error", "point_cloud.ply: is empty (0 bytes)",
         lambda w: w.write(PLY, "")),
    Case("cameras-json-is-a-folder", ["build", "{scene}"], 2, "error", "cameras.json: is a folder where a file belongs",
         _folder_named("cameras.json")),
    Case("ply-plain-point-cloud", ["inspect", f"{{scene}}/{PLY}"], 2, "error",
         "is a plain point cloud (x, y, z, colour), not Gaussians", _plain_point_cloud),
    # the cause named when the build yields nothing
    Case("gaussians-outside-every-camera", ["build", "{scene}", "--no-cache"], 2, "error",
         "3000 of 3000 Gaussians lie outside every camera's view", _cameras_elsewhere),
]
