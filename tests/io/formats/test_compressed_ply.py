"""SuperSplat / PlayCanvas compressed PLY: the real sample file, splat-transform's writing of
train-1000.ply (when installed), and hand-made good and bad files."""

import json

import numpy as np
import pytest
from splat_checks import assert_close, assert_decodes_like, assert_same, convert, match_order

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.gaussians import detect_format, read_gaussians
from pairgs_ros.io.scene import read_ply


def test_real_compressed_ply(real_data, capsys, tmp_path):
    path = real_data / "playcanvas_test.compressed.ply"
    assert detect_format(path) == "compressed-ply"
    scene = read_gaussians(path)
    assert len(scene) == 64 and scene.sh_degree == 3
    assert np.allclose(np.linalg.norm(scene.quats, axis=1), 1, atol=1e-6)
    assert np.isfinite(scene.opacity_logits).all() and (np.abs(scene.sh[:, 1:]) <= 4).all()
    assert main(["inspect", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["format"] == "compressed-ply" and summary["gaussians"] == 64
    with pytest.raises(PairGSError, match="compressed PLY, not an INRIA 3DGS PLY: read it with read_gaussians"):
        read_ply(path)
    assert_same(convert(tmp_path, path), scene)


def test_real_compressed_ply_decodes_like_splat_transform(real_data, splat_transform, tmp_path):
    run, _ = splat_transform
    source = real_data / "playcanvas_test.compressed.ply"
    run(source, tmp_path / "theirs.ply")
    assert_decodes_like(read_ply(tmp_path / "theirs.ply"), read_gaussians(source))


def test_compressed_ply_from_splat_transform(oracle_files, tmp_path):
    source, files, _ = oracle_files
    scene = read_gaussians(files["compressed"])
    extent = np.ptp(source.means, axis=0).max()
    reference = match_order(source, scene, extent / 1023)
    assert_close(scene, reference, means=extent / 1023, log_scales=np.ptp(source.log_scales) / 1023,
                  opacity=0.5 / 255 + 1e-6, dc=np.ptp(source.colors) / 255 / 0.28, rest=1 / 64 + 1e-6,
                  angle=0.3)
    assert_same(convert(tmp_path, files["compressed"]), scene)


def _compressed_ply(tmp_path, n=300):
    """A compressed PLY made by hand: positions at known fractions of one chunk box."""
    from plyfile import PlyData, PlyElement

    chunks = int(np.ceil(n / 256))
    bounds = np.zeros(chunks, dtype=[(name, "<f4") for name in (
        "min_x", "min_y", "min_z", "max_x", "max_y", "max_z", "min_scale_x", "min_scale_y", "min_scale_z",
        "max_scale_x", "max_scale_y", "max_scale_z")])
    for axis in "xyz":
        bounds[f"min_{axis}"], bounds[f"max_{axis}"] = -1, 3
        bounds[f"min_scale_{axis}"], bounds[f"max_scale_{axis}"] = -6, -2
    packed = np.zeros(n, dtype=[(name, "<u4") for name in (
        "packed_position", "packed_rotation", "packed_scale", "packed_color")])
    packed["packed_position"] = (2047 << 21) | (0 << 11) | 1023  # x = max, y = min, z ≈ middle
    packed["packed_rotation"] = (0 << 30) | (511 << 20) | (511 << 10) | 511  # w largest, others ≈ 0
    packed["packed_scale"] = 0
    packed["packed_color"] = (255 << 24) | (0 << 16) | (128 << 8) | 255
    path = tmp_path / "hand.compressed.ply"
    PlyData([PlyElement.describe(bounds, "chunk"), PlyElement.describe(packed, "vertex")]).write(str(path))
    return path, bounds, packed


def test_compressed_ply_hand_made_and_bad(tmp_path):
    from plyfile import PlyData, PlyElement

    path, bounds, packed = _compressed_ply(tmp_path)
    scene = read_gaussians(path)
    assert len(scene) == 300 and scene.sh_degree == 0
    np.testing.assert_allclose(scene.means[0], [3, -1, -1 + 4 * 1023 / 2047], atol=1e-6)
    np.testing.assert_allclose(scene.log_scales, -6)
    np.testing.assert_allclose(scene.colors[0], [1, 0, 128 / 255], atol=1e-6)  # no chunk colours: bytes
    assert np.abs(scene.quats[:, 0] - 1).max() < 1e-5 and scene.opacities.min() > 0.99
    few = PlyData([PlyElement.describe(bounds[:1], "chunk"), PlyElement.describe(packed, "vertex")])
    few.write(str(path))
    with pytest.raises(PairGSError, match="1 chunks for 300 splats, expected 2"):
        read_gaussians(path)
    sh = np.zeros(300, dtype=[(f"f_rest_{i}", "u1") for i in range(10)])
    PlyData([PlyElement.describe(bounds, "chunk"), PlyElement.describe(packed, "vertex"),
             PlyElement.describe(sh, "sh")]).write(str(path))
    with pytest.raises(PairGSError, match="'sh' element has 10 properties"):
        read_gaussians(path)
    PlyData([PlyElement.describe(bounds[:0], "chunk"), PlyElement.describe(packed[:0], "vertex")]).write(str(path))
    with pytest.raises(PairGSError, match="zero splats"):
        read_gaussians(path)
    bounds["max_x"][1] = np.nan
    PlyData([PlyElement.describe(bounds, "chunk"), PlyElement.describe(packed, "vertex")]).write(str(path))
    with pytest.raises(PairGSError, match="chunk bounds contain NaN"):
        read_gaussians(path)
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(PairGSError, match="not a readable PLY file") as info:
        read_gaussians(path)
    assert "\n" not in str(info.value)
