"""Splat file formats: the real sample files, files written by PlayCanvas splat-transform (an
independent implementation of every format, when installed) and hand-made bad files."""

import gzip
import io
import json
import os
import pathlib
import shutil
import struct
import subprocess
import zipfile

import numpy as np
import pytest
from conftest import REAL_DATA, random_scene
from scipy.spatial import cKDTree
from splat_files import coordinate_extension, write_splat, write_spz

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.formats.sog import _decode_plane
from pairgs_ros.io.gaussians import detect_format, read_gaussians
from pairgs_ros.io.scene import GaussianScene, read_ply, write_ply

#: where tests look for splat-transform: $PAIRGS_SPLAT_TRANSFORM (its CLI), else this npm prefix
SPLAT_TRANSFORM_PREFIX = pathlib.Path.home() / ".cache" / "pairgs_ros" / "splat-transform"


@pytest.fixture(scope="session")
def splat_transform():
    """(run(args), version) of the splat-transform CLI; skips when node or the package is absent."""
    cli = os.environ.get("PAIRGS_SPLAT_TRANSFORM") or str(SPLAT_TRANSFORM_PREFIX / "node_modules" / ".bin"
                                                           / "splat-transform")
    if shutil.which("node") is None or not os.path.isfile(cli):
        pytest.skip("splat-transform (npm @playcanvas/splat-transform) is not installed")
    package = pathlib.Path(os.path.realpath(cli)).parent.parent / "package.json"
    version = tuple(int(v) for v in json.loads(package.read_text())["version"].split(".")[:2])

    def run(*args):
        result = subprocess.run([cli, "-q", "-w", *map(str, args)], capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
    return run, version


def _spz_axes(version):
    """The axes splat-transform stores .spz in: RUB in 2.3-2.7 (the format's), raw PLY axes otherwise."""
    return "RUB" if (2, 3) <= version < (3, 0) else "RDF"


def _match(reference, scene, max_distance):
    """``reference`` reordered to ``scene``'s splat order (writers re-sort splats), by nearest centre."""
    distance, index = cKDTree(reference.means).query(scene.means)
    assert distance.max() <= max_distance and len(set(index)) == len(scene)
    return reference.subset(index)


def _angle_deg(a, b):
    dot = np.abs((a.quats.astype(np.float64) * b.quats).sum(1))
    return np.degrees(2 * np.arccos(np.clip(dot, 0, 1)))


def _assert_close(scene, reference, means, log_scales, opacity, dc, rest, angle_deg):
    """Within each field's quantisation (maximum absolute errors; angle in degrees); the SH
    rest is compared (and the degree must agree) unless ``rest`` is None."""
    assert len(scene) == len(reference)
    assert rest is None or scene.sh_degree == reference.sh_degree
    assert np.abs(scene.means - reference.means).max() <= means
    assert np.abs(scene.log_scales - reference.log_scales).max() <= log_scales
    assert np.abs(scene.opacities - reference.opacities).max() <= opacity
    if dc is not None:
        assert np.abs(scene.sh[:, 0] - reference.sh[:, 0]).max() <= dc
    if rest is not None:
        assert np.abs(scene.sh[:, 1:] - reference.sh[:, 1:]).max() <= rest
    assert _angle_deg(scene, reference).max() <= angle_deg


def _same(a, b):
    """Bit-equal stored parameters (quaternions up to sign and float32 rounding)."""
    assert len(a) == len(b) and a.sh_degree == b.sh_degree
    for name in ("means", "log_scales", "opacity_logits", "sh"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert _quat_error(a, b).max() < 1e-6


def _quat_error(a, b):
    """Per splat, the largest component difference of two quaternions, up to sign."""
    return np.minimum(np.abs(a.quats - b.quats).max(1), np.abs(a.quats + b.quats).max(1))


def _convert(tmp_path, source, name="converted.ply"):
    out = tmp_path / name
    assert main(["convert", str(source), str(out)]) == 0
    return read_ply(out)


# --------------------------------------------------------------------------- real files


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
    _same(_convert(tmp_path, path), scene)


def test_real_sog(real_data, capsys, tmp_path):
    folder = real_data / "playbot_lod3_sog"
    scene = read_gaussians(folder)
    assert len(scene) == 31000 and scene.sh_degree == 2
    assert np.allclose(np.linalg.norm(scene.quats, axis=1), 1, atol=1e-6)
    meta = json.loads((folder / "meta.json").read_text())["means"]
    undo = [np.sign(v) * np.expm1(np.abs(v)) for v in (np.array(meta["mins"]), np.array(meta["maxs"]))]
    np.testing.assert_allclose(scene.bounds(), undo, atol=1e-5)  # the meta's log-space box, undone
    _same(read_gaussians(folder / "meta.json"), scene)
    bundle = tmp_path / "playbot.sog"
    with zipfile.ZipFile(bundle, "w") as archive:
        for item in sorted(folder.iterdir()):
            archive.write(item, item.name)
    _same(read_gaussians(bundle), scene)
    for path in (folder, folder / "meta.json", bundle):
        assert main(["inspect", str(path), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["format"] == "sog" and summary["gaussians"] == 31000 and summary["sh_degree"] == 2
    _same(_convert(tmp_path, folder), scene)


def test_real_files_match_splat_transform(real_data, splat_transform, tmp_path):
    """splat-transform's decoding of the real files is the same as ours (bit for bit, except
    opacity logits, which it leaves infinite at bytes 0 and 255)."""
    run, _ = splat_transform
    for source in (real_data / "playcanvas_test.compressed.ply", real_data / "playbot_lod3_sog" / "meta.json"):
        out = tmp_path / f"{source.parent.name}.ply"
        run(source, out)
        theirs, ours = read_ply(out), read_gaussians(source)
        for name in ("means", "log_scales", "sh"):
            np.testing.assert_allclose(getattr(ours, name), getattr(theirs, name), atol=1e-6, err_msg=name)
        assert np.abs(ours.opacities - theirs.opacities).max() <= 0.5 / 255 + 1e-6
        assert _quat_error(ours, theirs).max() < 1e-6


def test_webp_lossless_planes_decode_to_exact_bytes(tmp_path):
    from PIL import Image

    texels = np.random.default_rng(0).integers(0, 256, size=(12, 16, 4), dtype=np.uint8)
    texels[0, :4, 3] = 0  # RGB under zero alpha must survive too
    buffer = io.BytesIO()
    Image.fromarray(texels, "RGBA").save(buffer, "WEBP", lossless=True, exact=True)
    decoded = _decode_plane(buffer.getvalue(), "p.webp", "x", 12 * 16)
    np.testing.assert_array_equal(decoded, texels.reshape(-1, 4))
    lossy = io.BytesIO()
    Image.fromarray(texels, "RGBA").save(lossy, "WEBP", quality=90)
    with pytest.raises(PairGSError, match="not a lossless WebP"):
        _decode_plane(lossy.getvalue(), "p.webp", "x", 12 * 16)


# --------------------------------------------------------------------------- written by splat-transform


@pytest.fixture(scope="module")
def oracle_files(splat_transform, tmp_path_factory):
    """train-1000.ply (SH degree 3) written by splat-transform in each format it writes."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"{REAL_DATA} is absent")
    run, version = splat_transform
    folder = tmp_path_factory.mktemp("oracle")
    source = REAL_DATA / "train-1000.ply"
    (folder / "sog").mkdir()
    outputs = {"compressed": folder / "t.compressed.ply", "spz4": folder / "t.spz", "sog": folder / "t.sog",
               "sog_folder": folder / "sog" / "meta.json"}
    for key, out in outputs.items():
        run(source, out, *(["-g", "cpu"] if key.startswith("sog") else []))
    outputs["spz3"] = folder / "t3.spz"
    run(source, outputs["spz3"], "--spz-version", "3")
    return read_ply(source), outputs, version


def test_compressed_ply_from_splat_transform(oracle_files, tmp_path):
    source, files, _ = oracle_files
    scene = read_gaussians(files["compressed"])
    extent = np.ptp(source.means, axis=0).max()
    reference = _match(source, scene, extent / 1023)
    _assert_close(scene, reference, means=extent / 1023, log_scales=np.ptp(source.log_scales) / 1023,
                  opacity=0.5 / 255 + 1e-6, dc=np.ptp(source.colors) / 255 / 0.28, rest=1 / 64 + 1e-6,
                  angle_deg=0.3)
    _same(_convert(tmp_path, files["compressed"]), scene)


@pytest.mark.parametrize("key", ["sog", "sog_folder"])
def test_sog_from_splat_transform(oracle_files, tmp_path, key):
    source, files, _ = oracle_files
    scene = read_gaussians(files[key] if key == "sog" else files[key].parent)
    reference = _match(source, scene, 0.01)
    # 16-bit positions in log space: the step grows with |x| as exp(|x|)
    step = np.exp(np.abs(reference.means)) * (2 * np.log1p(np.abs(source.means).max()) / 65535)
    assert (np.abs(scene.means - reference.means) <= step + 1e-6).all()
    # codebooks (256 k-means centres) for scales and colours, a palette for SH rest
    _assert_close(scene, reference, means=0.01, log_scales=0.05, opacity=1 / 255 + 1e-6, dc=0.03,
                  rest=0.1, angle_deg=1.5)
    assert np.abs(scene.sh[:, 1:] - reference.sh[:, 1:]).mean() < 0.01
    _same(_convert(tmp_path, files[key]), scene)


@pytest.mark.parametrize("key", ["spz4", "spz3"])
def test_spz_from_splat_transform(oracle_files, tmp_path, key):
    """The same scene as .spz and as .ply gives the same world points (within 24-bit fixed point)."""
    source, files, version = oracle_files
    scene = read_gaussians(files[key], spz_axes=_spz_axes(version))
    _assert_close(scene, source, means=0.5 / 4096 + 1e-6, log_scales=1 / 32 + 1e-6, opacity=0.5 / 255 + 1e-6,
                  dc=0.5 / 255 / 0.15 + 1e-6, rest=1 / 16 + 1 / 256, angle_deg=0.2)
    assert main(["convert", str(files[key]), str(tmp_path / "c.ply"), "--spz-axes", _spz_axes(version)]) == 0
    _same(read_ply(tmp_path / "c.ply"), scene)


def test_splat_read_like_splat_transform(real_data, splat_transform, tmp_path):
    run, _ = splat_transform
    source = read_ply(real_data / "train-1000.ply")
    path = tmp_path / "t.splat"
    write_splat(source, path)
    scene = read_gaussians(path)
    assert detect_format(path) == "splat" and scene.sh_degree == 0
    # each quaternion component truncated to 1/128: up to 2·asin(2/128) ≈ 1.8°
    _assert_close(scene, source, means=0, log_scales=1e-6, opacity=1 / 255 + 1e-6, dc=None,
                  rest=None, angle_deg=1.8)
    assert np.abs(scene.colors - source.colors).max() <= 1 / 255 + 1e-6  # clipped to [0, 1], truncated
    run(path, tmp_path / "theirs.ply")
    theirs = read_ply(tmp_path / "theirs.ply")
    for name in ("means", "log_scales", "sh"):
        np.testing.assert_allclose(getattr(scene, name), getattr(theirs, name), atol=1e-5, err_msg=name)
    assert np.abs(scene.opacities - theirs.opacities).max() <= 0.5 / 255 + 1e-6
    _same(_convert(tmp_path, path), scene)


# --------------------------------------------------------------------------- hand-made files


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
    _assert_close(scene, source, means=0.5 / 4096 + 1e-6, log_scales=1 / 32 + 1e-6, opacity=0.5 / 255 + 1e-6,
                  dc=0.5 / 255 / 0.15 + 1e-6, rest=0.5 / 128 + 1e-6, angle_deg=12 if version == 2 else 0.2)
    if version == 2:  # 8-bit x, y, z with w rebuilt: coarse only where w is small
        assert _angle_deg(scene, source)[np.abs(source.quats[:, 0]) > 0.3].max() < 1.5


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
    _same(read_gaussians(luf), expected)
    _same(read_gaussians(unmarked, spz_axes="RDF"), expected)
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
    for data, message in ((bytes(records[:-5]), "not a whole number of 32-byte splats"), (b"", "zero splats"),
                          (bytes([128] * 64), "all 2 Gaussians")):
        path.write_bytes(data)
        with pytest.raises(PairGSError, match=message):
            read_gaussians(path)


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


def _sog_bundle(real_data, tmp_path, edit=None, extra=()):
    """playbot's SOG as a .sog bundle, its meta.json changed by ``edit``; ``extra`` members
    (name, bytes) are added or replace planes."""
    folder = real_data / "playbot_lod3_sog"
    meta = json.loads((folder / "meta.json").read_text())
    if edit:
        edit(meta)
    replaced = dict(extra)
    path = tmp_path / "edited.sog"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("meta.json", json.dumps(meta))
        for item in sorted(folder.glob("*.webp")):
            archive.writestr(item.name, replaced.pop(item.name, None) or item.read_bytes())
        for name, data in replaced.items():
            archive.writestr(name, data)
    return path


def _labels_beyond_palette(real_data):
    """playbot's shN_labels plane with splat 0 pointing at palette entry 65535."""
    from PIL import Image

    texels = np.array(Image.open(real_data / "playbot_lod3_sog" / "shN_labels.webp").convert("RGBA"))
    texels[0, 0, :2] = 255
    buffer = io.BytesIO()
    Image.fromarray(texels, "RGBA").save(buffer, "WEBP", lossless=True, exact=True)
    return buffer.getvalue()


@pytest.mark.parametrize("case, message", [
    ("traversal", "is not a plain file name"),
    ("missing_plane", "no member 'nope.webp'"),
    ("version_1", "SOG version 1"),
    ("version_3", "SOG version 3 is not supported"),
    ("zero", "zero splats"),
    ("count_too_big", "plane means_l.webp is .* for 40000 entries"),
    ("short_codebook", "scales.codebook must be 256 finite numbers"),
    ("palette", "1 splats refer to shN palette entries beyond its 16384"),
    ("members", "zip bundle has 70 members"),
    ("not_json", "meta.json is not valid JSON"),
    ("not_zip", "not a readable .sog zip bundle"),
])
def test_bad_sog(real_data, tmp_path, case, message):
    edits = {
        "traversal": lambda m: m["quats"].update(files=["../quats.webp"]),
        "missing_plane": lambda m: m["scales"].update(files=["nope.webp"]),
        "version_1": lambda m: m.pop("version"),
        "version_3": lambda m: m.update(version=3),
        "zero": lambda m: m.update(count=0),
        "count_too_big": lambda m: m.update(count=40000),
        "short_codebook": lambda m: m["scales"].update(codebook=[0.0] * 10),
    }
    extra = [(f"x{i}.bin", b"") for i in range(62)] if case == "members" else ()
    if case == "palette":
        extra = [("shN_labels.webp", _labels_beyond_palette(real_data))]
    path = _sog_bundle(real_data, tmp_path, edits.get(case), extra)
    if case == "not_json":
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("meta.json", "{not json")
    elif case == "not_zip":
        path.write_bytes(b"PK\x03\x04" + b"\0" * 100)
    with pytest.raises(PairGSError, match=message) as info:
        read_gaussians(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_sog_folder_names_stay_inside(real_data, tmp_path):
    folder = tmp_path / "sog"
    shutil.copytree(real_data / "playbot_lod3_sog", folder)
    os.chmod(folder / "meta.json", 0o644)
    meta = json.loads((folder / "meta.json").read_text())
    meta["quats"]["files"] = [str(real_data / "playbot_lod3_sog" / "quats.webp")]  # absolute
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(PairGSError, match="is not a plain file name"):
        read_gaussians(folder)


def test_detect_format_and_unknown_files(tmp_path):
    garbage = tmp_path / "x.spz"
    garbage.write_bytes(b"hello world")
    with pytest.raises(PairGSError, match="unknown splat file format"):
        read_gaussians(garbage)
    ply = tmp_path / "really_a_ply.spz"
    write_ply(random_scene(n=5), ply)
    assert detect_format(ply) == "ply" and len(read_gaussians(ply)) == 5
    with pytest.raises(PairGSError, match="no such file"):
        read_gaussians(tmp_path / "missing.splat")
    with pytest.raises(PairGSError, match="folder is a splat only as PlayCanvas SOG"):
        detect_format(tmp_path)


def test_convert_cli_errors(tmp_path, capsys):
    bad = tmp_path / "bad.splat"
    bad.write_bytes(b"\0" * 33)
    assert main(["convert", str(bad), str(tmp_path / "out.ply")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}: ") and err.count("\n") == 1
    assert not (tmp_path / "out.ply").exists()
    good = tmp_path / "good.splat"
    write_splat(random_scene(n=5), good)
    assert main(["convert", str(good), str(tmp_path / "out.spz")]) == 2
    assert "give a .ply file name" in capsys.readouterr().err
    assert main(["convert", str(good), str(tmp_path / "out.ply")]) == 0
    assert "5 Gaussians, SH degree 0" in capsys.readouterr().out


def test_build_and_query_a_scene_whose_gaussians_are_spz(toy_scene_dir, tmp_path, capsys):
    """A scene folder holding its Gaussians as .spz (and no PLY) builds and answers a query."""
    folder, toy = toy_scene_dir
    scene_dir = tmp_path / "scene"
    shutil.copytree(folder, scene_dir, ignore=shutil.ignore_patterns("point_cloud", ".pairgs_cache"))
    write_spz(toy.scene, scene_dir / "scene.spz")
    assert main(["inspect", str(scene_dir), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["format"] == "spz" and summary["gaussians"] == len(toy.scene)
    cache = str(tmp_path / "cache")
    assert main(["build", str(scene_dir), "--cache-dir", cache]) == 0
    assert f"{len(toy.scene)} Gaussians" in capsys.readouterr().out
    out = tmp_path / "selected.ply"
    assert main(["query", str(scene_dir), "red ball", "--cache-dir", cache, "--json", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["points"] > 0
    distance, index = cKDTree(toy.scene.means).query(read_ply(out).means)
    balls = [label for label, name in enumerate(toy.names) if name == "red ball"]
    assert distance.max() < 1e-3 and np.isin(toy.labels[index], balls).mean() > 0.9
