"""nerfstudio transforms.json cameras, in their own frame and moved by dataparser_transforms.json."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.nerfstudio import read_transforms_json

TARGETS = np.array([[0.5, -0.2, 0.3], [-1.0, 0.4, 0.0], [0.2, 1.1, -0.6]])
EYES = np.array([[3.0, 1.0, 2.0], [-2.0, 3.0, 1.0], [1.0, -3.0, 2.5]])


def _opengl_look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """4×4 camera-to-world with OpenGL axes (x right, y up, looking along -z) at ``eye``."""
    back = (eye - target) / np.linalg.norm(eye - target)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    matrix = np.eye(4)
    matrix[:3, :3] = np.stack([right, np.cross(back, right), back], axis=1)
    matrix[:3, 3] = eye
    return matrix


def _write(folder, frames_extra=None, top=None, parser=None):
    """transforms.json with one frame per eye, looking at its target (in the saved frame)."""
    frames = [{"file_path": f"images/frame_{i:05d}.png", "transform_matrix": _opengl_look_at(e, t).tolist()}
              for i, (e, t) in enumerate(zip(EYES, TARGETS))]
    for frame in frames:
        frame.update(frames_extra or {})
    meta = {"camera_model": "OPENCV", "fl_x": 300.0, "fl_y": 310.0, "cx": 160.0, "cy": 120.0, "w": 320,
            "h": 240, "frames": frames[::-1], **(top or {})}
    (folder / "transforms.json").write_text(json.dumps(meta))
    if parser is not None:
        (folder / "dataparser_transforms.json").write_text(json.dumps(parser))
    return folder / "transforms.json"


def _project(camera, point):
    x = camera.world_to_camera[:3, :3] @ point + camera.world_to_camera[:3, 3]
    return np.array([camera.fx * x[0] / x[2] + camera.cx, camera.fy * x[1] / x[2] + camera.cy]), x[2]


def _check_cameras_see(cameras, to_training):
    """Each camera sees its (moved) target at the principal point, in front of it, with the
    saved frame's +z ("up" of the look-at) above the centre in the image (OpenCV y down)."""
    assert [c.name for c in cameras] == [f"frame_{i:05d}.png" for i in range(3)]
    for camera, target in zip(cameras, TARGETS):
        pixel, depth = _project(camera, to_training(target))
        assert depth > 0 and np.allclose(pixel, [160, 120], atol=1e-6)
        above, _ = _project(camera, to_training(target + [0, 0, 0.05]))
        assert above[1] < 120 - 1


def test_transforms_json_in_its_own_frame(tmp_path):
    cameras = read_transforms_json(_write(tmp_path))
    assert cameras[0].fx == 300 and cameras[0].fy == 310 and (cameras[0].width, cameras[0].height) == (320, 240)
    _check_cameras_see(cameras, lambda p: p)


def _rigid(rotvec, translation):
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    matrix[:3, 3] = translation
    return matrix


def test_dataparser_transform_moves_cameras_into_the_splat_frame(tmp_path):
    """The exported splat lives at x_train = s · T · A⁻¹ · x_saved (nerfstudio's data parser)."""
    applied = _rigid([0.1, -0.3, 0.2], [0.5, 0.0, -1.0])
    transform = _rigid([0.4, 0.2, -0.7], [0.3, -0.2, 0.1])
    scale, applied_scale = 0.37, 2.0
    path = _write(tmp_path, top={"applied_transform": applied[:3].tolist(), "applied_scale": applied_scale},
                  parser={"transform": transform[:3].tolist(), "scale": scale})
    moved = transform @ np.linalg.inv(applied)

    def to_training(point):
        return (scale / applied_scale) * (moved[:3, :3] @ point + moved[:3, 3])

    _check_cameras_see(read_transforms_json(path), to_training)


def test_legacy_colmap_applied_transform(tmp_path):
    (tmp_path / "colmap" / "sparse" / "0").mkdir(parents=True)
    legacy = np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]], dtype=float)
    path = _write(tmp_path, parser={"transform": np.eye(4)[:3].tolist(), "scale": 1.0})
    _check_cameras_see(read_transforms_json(path), lambda p: np.linalg.inv(legacy)[:3, :3] @ p)


def test_distortion_is_kept_with_a_warning(tmp_path):
    with pytest.warns(UserWarning, match="3 of 3 frames have lens distortion"):
        cameras = read_transforms_json(_write(tmp_path, frames_extra={"k1": 0.1, "p2": 0.01}))
    assert cameras[0].distortion == (0.1, 0.0, 0.0, 0.01)


@pytest.mark.parametrize("case, message", [
    ("fisheye", "camera_model 'OPENCV_FISHEYE' is not a pinhole model"),
    ("no_focal", "no 'fl_x'"),
    ("no_frames", "no 'frames' list"),
    ("bad_pose", "'transform_matrix' must be a finite 3x4"),
    ("bad_scale", "'scale' must be a positive number"),
    ("not_json", "not valid JSON"),
])
def test_bad_transforms_json(tmp_path, case, message):
    path = _write(tmp_path, parser={"transform": np.eye(4)[:3].tolist(),
                                    "scale": -1 if case == "bad_scale" else 1.0})
    meta = json.loads(path.read_text())
    if case == "fisheye":
        meta["camera_model"] = "OPENCV_FISHEYE"
    elif case == "no_focal":
        del meta["fl_x"]
    elif case == "no_frames":
        meta["frames"] = []
    elif case == "bad_pose":
        meta["frames"][1]["transform_matrix"] = [[1, 2], [3, 4]]
    path.write_text("{oops" if case == "not_json" else json.dumps(meta))
    with pytest.raises(PairGSError, match=message) as info:
        read_transforms_json(path)
    assert "\n" not in str(info.value)
