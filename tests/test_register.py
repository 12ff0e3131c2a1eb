"""``pairgs register``: the similarity from point pairs, its residuals, the printed tf2 command
and node parameters, and bad pairs files as one-line errors."""

import json
import shlex

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.register import read_pairs, register

ROTATION = Rotation.from_euler("zyx", [70, -20, 110], degrees=True)
SCALE, TRANSLATION = 0.37, np.array([0.4, -1.2, 0.8])
SCENE = np.array([[0.0, 0.0, 0.0], [1.0, 0.2, 0.0], [0.3, 1.5, 0.1], [-0.8, 0.4, 0.9], [0.5, -0.7, -0.4]])


def _robot(scene):
    return SCALE * ROTATION.apply(scene) + TRANSLATION


def test_exact_pairs_give_the_transform_back():
    fit = register(SCENE, _robot(SCENE))
    assert fit.scale == pytest.approx(SCALE, rel=1e-9)
    np.testing.assert_allclose(Rotation.from_quat(fit.rotation).as_matrix(), ROTATION.as_matrix(), atol=1e-9)
    np.testing.assert_allclose(fit.translation, TRANSLATION, atol=1e-9)
    assert fit.residuals.max() < 1e-9


def test_noisy_pairs_report_their_residuals():
    scene = np.random.default_rng(0).uniform(-1, 1, size=(12, 3))
    robot = _robot(scene)
    robot[2] += [0.0, 0.05, 0.0]  # one point measured 5 cm off
    fit = register(scene, robot)
    assert int(np.argmax(fit.residuals)) == 2 and 0.02 < fit.residuals[2] < 0.05
    assert fit.scale == pytest.approx(SCALE, rel=0.05)
    mirrored = register(scene, robot * [1, 1, -1])  # a robot frame with one axis flipped: no rotation fits
    assert np.sqrt(np.mean(mirrored.residuals ** 2)) > 0.1


@pytest.mark.parametrize("scene, robot, message", [
    (SCENE[:2], _robot(SCENE[:2]), "need at least 3 point pairs, got 2"),
    (np.outer(np.arange(4.0), [1, 2, 3]), np.outer(np.arange(4.0), [1, 0, 0]), "the scene points lie on a line"),
    (SCENE[:3], np.zeros((3, 3)), "the robot points lie on a line"),
])
def test_degenerate_pairs_are_refused(scene, robot, message):
    with pytest.raises(PairGSError, match=message):
        register(scene, robot)


def test_command_prints_the_node_parameters_and_a_static_transform_that_reproduces_the_pairs(tmp_path, capsys):
    pairs = tmp_path / "pairs.txt"
    lines = ["# scene x y z, robot x y z"] + [", ".join(f"{v:.9f}" for v in row) + "  # picked in RViz"
                                              for row in np.hstack([SCENE, _robot(SCENE)])]
    pairs.write_text("\n".join(lines) + "\n\n")
    assert main(["register", str(pairs), "--frame", "table"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"scale {SCALE:.6g}; residuals over 5 pairs: rms ")
    assert out[1] == f"node:  pairgs_node --ros-args -p scene_scale:={SCALE:.6g} -p frame_id:=pairgs_scene ..."
    words = shlex.split(out[2].split("tf2:", 1)[1])
    assert words[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    named = dict(zip(words[4::2], words[5::2]))
    assert named["--frame-id"] == "table" and named["--child-frame-id"] == "pairgs_scene"
    translation = [float(named[f"--{axis}"]) for axis in "xyz"]
    rotation = Rotation.from_quat([float(named[f"--q{axis}"]) for axis in "xyzw"])
    in_scene_frame = SCALE * SCENE  # what the node publishes with that scene_scale
    np.testing.assert_allclose(rotation.apply(in_scene_frame) + translation, _robot(SCENE), atol=1e-4)
    assert main(["register", str(pairs), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["scale"] == pytest.approx(SCALE) and len(report["residuals"]) == 5 and report["max"] < 1e-6


@pytest.mark.parametrize("text, message", [
    ("1 2 3 4 5\n", "pairs.txt: line 1: expected 6 finite numbers"),
    ("0 0 0 0 0 0\n1 2 x 4 5 6\n", "pairs.txt: line 2: not numbers: '1 2 x 4 5 6'"),
    ("0 0 0 0 0 nan\n", "pairs.txt: line 1: expected 6 finite numbers"),
    ("0 0 0 1 1 1\n1 0 0 2 1 1\n", "pairs.txt: need at least 3 point pairs, got 2"),
])
def test_bad_pairs_files_are_one_line_errors(tmp_path, capsys, text, message):
    pairs = tmp_path / "pairs.txt"
    pairs.write_text(text)
    assert main(["register", str(pairs)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err


def test_a_missing_pairs_file_is_named(tmp_path, capsys):
    assert main(["register", str(tmp_path / "none.txt")]) == 2
    assert "none.txt: cannot be read (No such file or directory)" in capsys.readouterr().err
    with pytest.raises(PairGSError, match="cannot be read"):
        read_pairs(tmp_path)
