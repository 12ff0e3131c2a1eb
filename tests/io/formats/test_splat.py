"""antimatter15 .splat: read like splat-transform reads it (when installed), and edge cases."""

import struct

import numpy as np
import pytest
from conftest import random_scene
from splat_checks import assert_close, assert_same, convert
from splat_files import write_splat

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.gaussians import detect_format, read_gaussians
from pairgs_ros.io.scene import read_ply


def test_splat_read_like_splat_transform(real_data, splat_transform, tmp_path):
    run, _ = splat_transform
    source = read_ply(real_data / "train-1000.ply")
    path = tmp_path / "t.splat"
    write_splat(source, path)
    scene = read_gaussians(path)
    assert detect_format(path) == "splat" and scene.sh_degree == 0
    # each quaternion component truncated to 1/128: up to 2·asin(2/128) ≈ 1.8°
    assert_close(scene, source, means=0, log_scales=1e-6, opacity=1 / 255 + 1e-6, dc=None,
                  rest=None, angle=1.8)
    assert np.abs(scene.colors - source.colors).max() <= 1 / 255 + 1e-6  # clipped to [0, 1], truncated
    run(path, tmp_path / "theirs.ply")
    theirs = read_ply(tmp_path / "theirs.ply")
    for name in ("means", "log_scales", "sh"):
        np.testing.assert_allclose(getattr(scene, name), getattr(theirs, name), atol=1e-5, err_msg=name)
    assert np.abs(scene.opacities - theirs.opacities).max() <= 0.5 / 255 + 1e-6
    assert_same(convert(tmp_path, path), scene)


def test_splat_edge_cases(tmp_path):
    source = random_scene(n=10, seed=4)
    path = tmp_path / "a.splat"
    write_splat(source, path)
    records = bytearray(path.read_bytes())
    records[0:4] = struct.pack("<f", float("nan"))      # splat 0: NaN position
    records[32 + 12:32 + 16] = struct.pack("<f", 0.0)   # splat 1: zero scale
    records[64 + 28:64 + 32] = bytes([128] * 4)         # splat 2: zero quaternion
    path.write_bytes(bytes(records))
    with pytest.warns(UserWarning, match="dropped 3 of 10"):
        scene = read_gaussians(path)
    np.testing.assert_array_equal(scene.means, source.means[3:])
    for data, message in ((bytes(records[:-5]), "not a whole number of 32-byte splats"), (b"", r"is empty \(0 bytes\)"),
                          (bytes([128] * 64), "all 2 Gaussians")):
        path.write_bytes(data)
        with pytest.raises(PairGSError, match=message):
            read_gaussians(path)
