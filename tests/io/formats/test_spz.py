"""Niantic SPZ: splat-transform's writing of train-1000.ply (when installed) and hand-made files
of versions 2-4, their axes, and bad files."""

import gzip
import struct

import numpy as np
import pytest
from conftest import random_scene
from splat_checks import angle_deg, assert_close, assert_same
from splat_files import coordinate_extension, write_spz

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.gaussians import read_gaussians
from pairgs_ros.io.scene import GaussianScene, read_ply


def _spz_axes(version):
    """The axes splat-transform stores .spz in: RUB in 2.3-2.7 (the format's), raw PLY axes otherwise."""
    return "RUB" if (2, 3) <= version < (3, 0) else "RDF"


@pytest.mark.parametrize("key", ["spz4", "spz3"])
def test_spz_from_splat_transform(oracle_files, tmp_path, key):
    """The same scene as .spz and as .ply gives the same world points (within 24-bit fixed point)."""
    source, files, version = oracle_files
    scene = read_gaussians(files[key], spz_axes=_spz_axes(version))
    assert_close(scene, source, means=0.5 / 4096 + 1e-6, log_scales=1 / 32 + 1e-6, opacity=0.5 / 255 + 1e-6,
                  dc=0.5 / 255 / 0.15 + 1e-6, rest=1 / 16 + 1 / 256, angle=0.2)
    assert main(["convert", str(files[key]), str(tmp_path / "c.ply"), "--spz-axes", _spz_axes(version)]) == 0
    assert_same(read_ply(tmp_path / "c.ply"), scene)


def _spz_scene(n, seed, degree):
    """A random scene within what spz stores: SH rest in (-1, 1), colours within ±3."""
    scene = random_scene(n=n, seed=seed, degree=degree)
    sh = np.clip(scene.sh, -0.95, 0.95)
    return GaussianScene(means=scene.means, quats=scene.quats, log_scales=scene.log_scales,
                         opacity_logits=scene.opacity_logits, sh=sh)


@pytest.mark.parametrize("version", [2, 3, 4])
def test_spz_versions_hand_made(tmp_path, version):
    source = _spz_scene(300, version, 2)
    path = tmp_path / "s.spz"
    write_spz(source, path, version=version)
    scene = read_gaussians(path)
    assert_close(scene, source, means=0.5 / 4096 + 1e-6, log_scales=1 / 32 + 1e-6, opacity=0.5 / 255 + 1e-6,
                  dc=0.5 / 255 / 0.15 + 1e-6, rest=0.5 / 128 + 1e-6, angle=12 if version == 2 else 0.2)
    if version == 2:  # 8-bit x, y, z with w rebuilt: coarse only where w is small
        assert angle_deg(scene, source)[np.abs(source.quats[:, 0]) > 0.3].max() < 1.5


def test_spz_axes_from_the_coordinate_system_extension(tmp_path):
    source = _spz_scene(50, 1, 3)
    rdf = tmp_path / "rdf.spz"
    write_spz(source, rdf, axes_flip=(1, 1, 1), extensions=coordinate_extension(6))  # says RDF
    luf = tmp_path / "luf.spz"
    write_spz(source, luf, axes_flip=(-1, -1, 1), extensions=coordinate_extension(7))  # says LUF
    unmarked = tmp_path / "raw.spz"
    write_spz(source, unmarked, axes_flip=(1, 1, 1))
    expected = read_gaussians(rdf)
    assert np.abs(expected.means - source.means).max() <= 0.5 / 4096 + 1e-6
    assert_same(read_gaussians(luf), expected)
    assert_same(read_gaussians(unmarked, spz_axes="RDF"), expected)
    flipped = read_gaussians(unmarked)  # no extension: the format's RUB, so y and z flip
    np.testing.assert_allclose(flipped.means, expected.means * [1, -1, -1], atol=1e-6)
    with_gzip = tmp_path / "v3.spz"
    write_spz(source, with_gzip, version=3, axes_flip=(-1, -1, 1), extensions=coordinate_extension(7))
    assert np.abs(read_gaussians(with_gzip).means - source.means).max() <= 0.5 / 4096 + 1e-6
    rotated = tmp_path / "rfu.spz"
    write_spz(source, rotated, extensions=coordinate_extension(12))
    with pytest.raises(PairGSError, match="rotated axes RFU"):
        read_gaussians(rotated)
    with pytest.raises(PairGSError, match="spz_axes"):
        read_gaussians(unmarked, spz_axes="XYZ")


def test_spz_degree_4_keeps_degree_3_with_a_warning(tmp_path):
    source = random_scene(n=20, seed=2, degree=3)
    path = tmp_path / "d4.spz"
    write_spz(source, path, degree=4)
    with pytest.warns(UserWarning, match="dropped SH band 4"):
        scene = read_gaussians(path)
    assert scene.sh_degree == 3


def _spz_bytes(tmp_path, version=4):
    path = tmp_path / "base.spz"
    write_spz(random_scene(n=40, seed=3, degree=1), path, version=version)
    return path.read_bytes()


@pytest.mark.parametrize("case, message", [
    ("truncated_v4", "truncated"),
    ("truncated_gzip", "corrupt gzip stream|truncated"),
    ("wrong_magic", "not an SPZ file \\(no NGSP magic\\)"),
    ("version_1", "SPZ version 1 is not supported"),
    ("version_9", "SPZ version 9 is not supported"),
    ("zero", "zero splats"),
    ("huge_count", "more than a"),
    ("garbage_zstd", "corrupt zstd stream"),
    ("trailing", "bytes after the last stream"),
])
def test_bad_spz(tmp_path, case, message):
    data = bytearray(_spz_bytes(tmp_path, version=3 if case in ("truncated_gzip", "wrong_magic") else 4))
    if case == "truncated_v4":
        data = data[:-20]
    elif case == "truncated_gzip":
        data = data[: len(data) // 2]
    elif case == "wrong_magic":
        data = gzip.compress(b"NGSX" + gzip.decompress(bytes(data))[4:])
    elif case.startswith("version"):
        data[4:8] = struct.pack("<I", int(case.split("_")[1]))
    elif case == "zero":
        data[8:12] = struct.pack("<I", 0)
    elif case == "huge_count":
        data[8:12] = struct.pack("<I", 2_000_000_000)
    elif case == "garbage_zstd":
        toc_end = 32 + 16 * data[15]
        data[toc_end: toc_end + 8] = b"\xff" * 8
    elif case == "trailing":
        data += b"\0\0\0"
    path = tmp_path / "bad.spz"
    path.write_bytes(bytes(data))
    with pytest.raises(PairGSError, match=message) as info:
        read_gaussians(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)
