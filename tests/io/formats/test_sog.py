"""PlayCanvas SOG: the real sample (folder, meta.json, .sog bundle), splat-transform's writing of
train-1000.ply (when installed), and hand-made bad files."""

import io
import json
import os
import shutil
import zipfile

import numpy as np
import pytest
from splat_checks import assert_close, assert_decodes_like, assert_same, convert, match_order

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.formats.sog import _decode_plane, sog_files
from pairgs_ros.io.gaussians import read_gaussians
from pairgs_ros.io.scene import read_ply


def test_real_sog(real_data, capsys, tmp_path):
    folder = real_data / "playbot_lod3_sog"
    scene = read_gaussians(folder)
    assert len(scene) == 31000 and scene.sh_degree == 2
    assert np.allclose(np.linalg.norm(scene.quats, axis=1), 1, atol=1e-6)
    meta = json.loads((folder / "meta.json").read_text())["means"]
    undo = [np.sign(v) * np.expm1(np.abs(v)) for v in (np.array(meta["mins"]), np.array(meta["maxs"]))]
    np.testing.assert_allclose(scene.bounds(), undo, atol=1e-5)  # the meta's log-space box, undone
    assert_same(read_gaussians(folder / "meta.json"), scene)
    bundle = tmp_path / "playbot.sog"
    with zipfile.ZipFile(bundle, "w") as archive:
        for item in sorted(folder.iterdir()):
            archive.write(item, item.name)
    assert_same(read_gaussians(bundle), scene)
    for path in (folder, folder / "meta.json", bundle):
        assert main(["inspect", str(path), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["format"] == "sog" and summary["gaussians"] == 31000 and summary["sh_degree"] == 2
    assert_same(convert(tmp_path, folder), scene)


def test_real_sog_decodes_like_splat_transform(real_data, splat_transform, tmp_path):
    run, _ = splat_transform
    source = real_data / "playbot_lod3_sog" / "meta.json"
    run(source, tmp_path / "theirs.ply")
    assert_decodes_like(read_ply(tmp_path / "theirs.ply"), read_gaussians(source))


def test_sog_files_are_the_meta_and_its_planes(real_data, tmp_path):
    folder = real_data / "playbot_lod3_sog"
    planes = sorted({name for entry in json.loads((folder / "meta.json").read_text()).values()
                     if isinstance(entry, dict) for name in entry.get("files", [])})
    expected = [str(folder / "meta.json")] + [str(folder / name) for name in planes]
    assert len(expected) > 2
    assert sog_files(folder) == sog_files(folder / "meta.json") == expected
    assert sog_files(tmp_path / "scene.sog") == [str(tmp_path / "scene.sog")]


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


@pytest.mark.parametrize("key", ["sog", "sog_folder"])
def test_sog_from_splat_transform(oracle_files, tmp_path, key):
    source, files, _ = oracle_files
    scene = read_gaussians(files[key] if key == "sog" else files[key].parent)
    reference = match_order(source, scene, 0.01)
    # 16-bit positions in log space: the step grows with |x| as exp(|x|)
    step = np.exp(np.abs(reference.means)) * (2 * np.log1p(np.abs(source.means).max()) / 65535)
    assert (np.abs(scene.means - reference.means) <= step + 1e-6).all()
    # codebooks (256 k-means centres) for scales and colours, a palette for SH rest
    assert_close(scene, reference, means=0.01, log_scales=0.05, opacity=1 / 255 + 1e-6, dc=0.03,
                  rest=0.1, angle=1.5)
    assert np.abs(scene.sh[:, 1:] - reference.sh[:, 1:]).mean() < 0.01
    assert_same(convert(tmp_path, files[key]), scene)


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
