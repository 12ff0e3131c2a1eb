"""Cameras from whichever file holds them: the format told once, the reader it picks, the files
hashed, and the warning for repeated image names."""

import json

import numpy as np
import pytest
from colmap_files import write_model

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.reader import camera_files, camera_format, read_cameras

_ENTRY = {"img_name": "a.png", "width": 64, "height": 48, "position": [0, 0, -2], "rotation": np.eye(3).tolist(),
          "fx": 50.0, "fy": 50.0}
_FRAME = {"file_path": "images/a.png", "transform_matrix": np.eye(4).tolist()}


def _transforms(folder, frames):
    path = folder / "transforms.json"
    path.write_text(json.dumps({"fl_x": 50, "fl_y": 50, "w": 64, "h": 48, "frames": frames}))
    return path


def test_each_format_is_told_and_read(tmp_path):
    listed = tmp_path / "cameras.json"
    listed.write_text(json.dumps([_ENTRY]))
    transforms = _transforms(tmp_path, [_FRAME])
    write_model(tmp_path / "sparse", [(1, "PINHOLE", 64, 48, (50.0, 50.0, 32.0, 24.0))],
                [(1, (1.0, 0.0, 0.0, 0.0), (0, 0, 2), 1, "a.png")])
    for path, kind in ((listed, "cameras.json"), (transforms, "transforms.json"), (tmp_path / "sparse", "colmap")):
        assert camera_format(path) == kind
        (camera,) = read_cameras(path, kind)
        assert camera.name == "a.png" and (camera.width, camera.height) == (64, 48)
        assert [c.name for c in read_cameras(path)] == ["a.png"]
    with pytest.raises(PairGSError, match="not a cameras.json, transforms.json or COLMAP model folder"):
        camera_format(tmp_path / "cameras.txt")


def test_a_format_given_is_not_told_again(tmp_path):
    """Told "cameras.json", a transforms.json is read as one (and refused: it is no list)."""
    path = _transforms(tmp_path, [_FRAME])
    with pytest.raises(PairGSError, match="expected a non-empty JSON list of cameras"):
        read_cameras(path, "cameras.json")


def test_camera_files(tmp_path):
    transforms = _transforms(tmp_path, [_FRAME])
    assert camera_files(transforms) == [str(transforms)]
    (tmp_path / "dataparser_transforms.json").write_text("{}")
    assert camera_files(transforms) == [str(transforms), str(tmp_path / "dataparser_transforms.json")]
    listed = tmp_path / "cameras.json"
    listed.write_text(json.dumps([_ENTRY]))
    assert camera_files(listed) == [str(listed)]  # a dataparser file beside a cameras.json is not its
    write_model(tmp_path / "sparse", [(1, "PINHOLE", 64, 48, (50.0, 50.0, 32.0, 24.0))],
                [(1, (1.0, 0.0, 0.0, 0.0), (0, 0, 2), 1, "a.png")])
    (tmp_path / "sparse" / "points3D.bin").write_bytes(b"")
    assert camera_files(tmp_path / "sparse") == [str(tmp_path / "sparse" / name)
                                                 for name in ("cameras.bin", "images.bin")]


def test_repeated_image_names_warn_once(tmp_path):
    path = _transforms(tmp_path, [_FRAME, {**_FRAME, "file_path": "other/a.png"}])
    with pytest.warns(UserWarning, match="1 of 2 cameras repeat the image name of an earlier one"):
        assert len(read_cameras(path)) == 2
