import dataclasses
import warnings

import numpy as np
import pytest
from conftest import random_scene
from plyfile import PlyData, PlyElement

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.gaussians import detect_format
from pairgs_ros.io.scene import SH_C0, GaussianScene, read_ply, write_ply


def _arrays_equal(a, b):
    names = ["means", "quats", "log_scales", "opacity_logits", "sh"]
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in names)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
@pytest.mark.parametrize("normals", [False, True])
def test_ply_round_trip_is_exact(tmp_path, degree, normals):
    scene = random_scene(n=300, seed=degree, degree=degree, normals=normals)
    write_ply(scene, tmp_path / "a.ply", normals=normals)
    again = read_ply(tmp_path / "a.ply")
    assert again.sh_degree == degree
    assert _arrays_equal(scene, again)
    assert (again.normals is not None) == normals
    if normals:
        assert np.array_equal(again.normals, scene.normals)
    np.testing.assert_array_equal(again.opacities, scene.opacities)
    np.testing.assert_array_equal(again.scales, scene.scales)


def test_f_rest_is_channel_major(tmp_path):
    scene = random_scene(n=5, degree=1)
    write_ply(scene, tmp_path / "a.ply")
    vertex = PlyData.read(str(tmp_path / "a.ply"))["vertex"]
    # f_rest_0..2 are the three degree-1 coefficients of the red channel.
    np.testing.assert_array_equal(vertex["f_rest_1"], scene.sh[:, 2, 0])
    np.testing.assert_array_equal(vertex["f_rest_3"], scene.sh[:, 1, 1])


def test_activation_on_load(tmp_path):
    scene = random_scene(n=50)
    write_ply(scene, tmp_path / "a.ply")
    vertex = PlyData.read(str(tmp_path / "a.ply"))["vertex"]
    np.testing.assert_allclose(read_ply(tmp_path / "a.ply").opacities,
                               1 / (1 + np.exp(-vertex["opacity"].astype(np.float64))), rtol=1e-6)
    np.testing.assert_allclose(read_ply(tmp_path / "a.ply").scales[:, 1],
                               np.exp(vertex["scale_1"].astype(np.float64)), rtol=1e-6)


def test_from_arrays_and_colors():
    means = np.zeros((2, 3))
    scene = GaussianScene.from_arrays(means, [[2, 0, 0, 0], [0, 0, 3, 0]], [[0.1, 0.2, 0.3]] * 2,
                                      [0.25, 1.0], [[1, 0, 0.5], [0.2, 0.4, 0.6]])
    assert len(scene) == 2 and scene.sh_degree == 0
    np.testing.assert_allclose(scene.quats, [[1, 0, 0, 0], [0, 0, 1, 0]])
    np.testing.assert_allclose(scene.scales, [[0.1, 0.2, 0.3]] * 2, rtol=1e-6)
    np.testing.assert_allclose(scene.opacities, [0.25, 1.0], rtol=1e-6)
    np.testing.assert_allclose(scene.colors, [[1, 0, 0.5], [0.2, 0.4, 0.6]], atol=1e-6)
    np.testing.assert_allclose(scene.sh[1, 0], (np.array([0.2, 0.4, 0.6]) - 0.5) / SH_C0, rtol=1e-6)
    with pytest.raises(PairGSError, match="zero-norm"):
        GaussianScene.from_arrays(means, np.zeros((2, 4)), np.ones((2, 3)), [0.5, 0.5], np.zeros((2, 3)))
    with pytest.raises(PairGSError, match="shape"):
        GaussianScene.from_arrays(means, np.ones((3, 4)), np.ones((2, 3)), [0.5, 0.5], np.zeros((2, 3)))


def test_subset_keeps_order():
    scene = random_scene(n=10, degree=2)
    part = scene.subset(np.array([7, 2]))
    np.testing.assert_array_equal(part.means, scene.means[[7, 2]])
    assert part.sh.shape == (2, 9, 3)


def test_real_files(real_data):
    train = read_ply(real_data / "train-1000.ply")
    assert len(train) == 1000 and train.sh_degree == 3 and train.normals is not None
    donut = read_ply(real_data / "donut_fused.ply")
    assert len(donut) == 45624 and donut.sh_degree == 0 and donut.normals is None
    np.testing.assert_allclose(np.linalg.norm(donut.quats, axis=1), 1, atol=1e-6)
    assert ((donut.opacities > 0) & (donut.opacities < 1)).all()


def _write_vertices(path, columns, fmt_ascii=False):
    records = np.zeros(len(next(iter(columns.values()))), dtype=[(k, "<f4") for k in columns])
    for key, value in columns.items():
        records[key] = value
    PlyData([PlyElement.describe(records, "vertex")], text=fmt_ascii).write(str(path))


def _columns(n=4, **overrides):
    cols = {k: np.zeros(n) for k in ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
                                     "scale_0", "scale_1", "scale_2", "rot_1", "rot_2", "rot_3"]}
    cols["rot_0"] = np.ones(n)
    cols.update(overrides)
    return cols


def test_ascii_ply(tmp_path):
    _write_vertices(tmp_path / "a.ply", _columns(x=[1, 2, 3, 4]), fmt_ascii=True)
    assert read_ply(tmp_path / "a.ply").means[:, 0].tolist() == [1, 2, 3, 4]


def test_nan_gaussians_dropped_with_a_count(tmp_path):
    _write_vertices(tmp_path / "a.ply", _columns(x=[0, np.nan, 0, 0], scale_2=[0, 0, np.inf, 0],
                                                 rot_0=[1, 1, 1, 0]))
    with pytest.warns(UserWarning, match="dropped 3 of 4"):
        scene = read_ply(tmp_path / "a.ply")
    assert len(scene) == 1


@pytest.mark.parametrize("degree", [0, 3])
def test_a_ply_of_zero_gaussians_round_trips(tmp_path, degree):
    path = tmp_path / "empty.ply"
    write_ply(random_scene(n=5, degree=degree).subset(np.zeros(0, np.int64)), path)
    scene = read_ply(path)
    assert len(scene) == 0 and scene.sh_degree == degree and scene.means.shape == (0, 3)
    _write_vertices(tmp_path / "other.ply", {k: np.zeros(0) for k in _columns()})  # a PLY not written here
    assert len(read_ply(tmp_path / "other.ply")) == 0


@pytest.mark.parametrize("case, message", [
    ("truncated", "early end-of-file"),
    ("missing", "missing required vertex properties: opacity"),
    ("all_nan", "all 4 Gaussians"),
    ("zero_quats", "zero-norm"),
    ("bad_rest", "f_rest"),
    ("not_ply", "not a readable PLY"),
])
def test_bad_ply(tmp_path, case, message):
    path = tmp_path / "bad.ply"
    if case == "truncated":
        write_ply(random_scene(n=100), path)
        path.write_bytes(path.read_bytes()[:-100])
    elif case == "missing":
        cols = _columns()
        del cols["opacity"]
        _write_vertices(path, cols)
    elif case == "all_nan":
        _write_vertices(path, _columns(y=np.full(4, np.nan)))
    elif case == "zero_quats":
        _write_vertices(path, _columns(rot_0=np.zeros(4)))
    elif case == "bad_rest":
        _write_vertices(path, _columns(f_rest_0=np.zeros(4), f_rest_1=np.zeros(4), f_rest_2=np.zeros(4)))
    else:
        path.write_text("hello\n")
    with pytest.raises(PairGSError, match=message) as info:
        read_ply(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_huge_log_scales_are_clipped_where_used_and_kept_as_stored(tmp_path):
    scene = random_scene(n=10)
    log_scales = scene.log_scales.copy()
    log_scales[:3, 1] = [100.0, -100.0, 25.0]
    write_ply(dataclasses.replace(scene, log_scales=log_scales), tmp_path / "a.ply")
    scene = read_ply(tmp_path / "a.ply")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no bare numpy overflow notice
        with pytest.warns(UserWarning, match=r"3 of 10 Gaussians have a log-scale beyond ±20; clipped") as seen:
            scales = scene.scales
    assert len(seen) == 1 and np.isfinite(scales).all() and scales[0, 1] == np.float32(np.exp(20.0))
    np.testing.assert_array_equal(scene.log_scales, log_scales)  # the stored values, bit for bit
    write_ply(scene, tmp_path / "b.ply")
    np.testing.assert_array_equal(read_ply(tmp_path / "b.ply").log_scales, log_scales)


def _nerfstudio_rgb_ply(path, n=6, dtype="u1"):
    """A PLY laid out as ns-export gaussian-splat --ply-color-mode rgb writes it."""
    names = ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "opacity",
             "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    records = np.zeros(n, dtype=[(name, dtype if name in ("red", "green", "blue") else "<f4") for name in names])
    rng = np.random.default_rng(0)
    for name in ("x", "y", "z", "opacity"):
        records[name] = rng.normal(size=n)
    for name in ("scale_0", "scale_1", "scale_2"):
        records[name] = -3
    records["rot_0"] = 1
    colours = rng.integers(0, 256, size=(n, 3))
    for index, name in enumerate(("red", "green", "blue")):
        records[name] = colours[:, index] if dtype == "u1" else colours[:, index] / 255
    PlyData([PlyElement.describe(records, "vertex")], byte_order="<",
            comments=["Generated by Nerstudio 1.1.5", "Vertical Axis: z"]).write(str(path))
    return colours / 255


@pytest.mark.parametrize("dtype", ["u1", "<f4"])
def test_nerfstudio_rgb_ply(tmp_path, dtype):
    path = tmp_path / "splat.ply"
    colours = _nerfstudio_rgb_ply(path, dtype=dtype)
    assert detect_format(path) == "nerfstudio-ply"
    scene = read_ply(path)
    assert len(scene) == 6 and scene.sh_degree == 0
    np.testing.assert_allclose(scene.colors, colours, atol=1e-6)
