"""The table of splat formats: detection by content, and one entry (a fake format here) reaching
detection, reading, discovery, hashing, the CLI and the documentation check."""

import json
import pathlib
import re

import numpy as np
import pytest
from conftest import ROOT, random_scene
from splat_files import write_spz

from pairgs_ros.cli import build_parser, main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.discovery import discover
from pairgs_ros.io.formats import registry
from pairgs_ros.io.formats.registry import SplatFormat, describe_inputs, splat_suffixes
from pairgs_ros.io.formats.sniff import starts_with
from pairgs_ros.io.gaussians import detect_format, gaussian_files, read_gaussians
from pairgs_ros.io.scene import GaussianScene, write_ply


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


def test_content_wins_over_the_name(tmp_path):
    """Magic bytes before the name; the headerless .splat only when no format claims the file."""
    spz = tmp_path / "scene.splat"
    write_spz(random_scene(n=5), spz)
    assert detect_format(spz) == "spz"
    ply = tmp_path / "scene.sog"
    write_ply(random_scene(n=5), ply)
    assert detect_format(ply) == "ply"
    no_vertex = tmp_path / "cloud.splat"
    no_vertex.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement face 0\nend_header\n")
    with pytest.raises(PairGSError, match="without a 'vertex' element"):
        detect_format(no_vertex)
    not_sog = tmp_path / "meta.json"
    not_sog.write_text(json.dumps({"frames": []}))
    with pytest.raises(PairGSError, match=re.escape(f"unknown splat file format (expected {describe_inputs()})")):
        detect_format(not_sog)


def test_describe_inputs_names_every_suffix_and_folder_format():
    assert describe_inputs() == ("a .ply, .compressed.ply, .sog, .spz or .splat file, or a PlayCanvas SOG "
                                 "folder or its meta.json")
    assert splat_suffixes() == (".ply", ".compressed.ply", ".sog", ".spz", ".splat")


# --------------------------------------------------------------------------- the documentation


def _documented_formats():
    """(name, files cell) per row of docs/formats.md's table of formats."""
    text = (ROOT / "docs" / "formats.md").read_text()
    rows = re.findall(r"^\| `([\w-]+)` \| (.*?) \|", text, flags=re.MULTILINE)
    order = re.search(r"point_cloud/iteration_<N>/point_cloud\.<ext>` at the largest `N` that has one, "
                      r"trying\s+(.*?) in that order", text, flags=re.DOTALL)
    return rows, re.findall(r"`(\.[\w.]+)`", order.group(1))


def documentation_problems():
    """What docs/formats.md says differently from the table (empty when they agree)."""
    rows, order = _documented_formats()
    problems = []
    if [name for name, _ in rows] != [entry.name for entry in registry.FORMATS]:
        problems.append(f"table rows {[name for name, _ in rows]} are not the formats "
                        f"{[entry.name for entry in registry.FORMATS]}")
    for name, cell in rows:
        entry = next((entry for entry in registry.FORMATS if entry.name == name), None)
        missing = [suffix for suffix in entry.suffixes if not re.search(rf"`[^`]*{re.escape(suffix)}`", cell)] \
            if entry else []
        if missing:
            problems.append(f"row {name} does not name {missing}")
    if tuple(order) != splat_suffixes():
        problems.append(f"the iteration order {order} is not {splat_suffixes()}")
    return problems


def test_docs_table_lists_the_formats_of_the_table():
    assert documentation_problems() == []


# --------------------------------------------------------------------------- a format added


def _read_fake(path, fake_scale=1.0):
    """A fake format: ``FAKE`` then float32 x, y, z per splat."""
    means = np.frombuffer(pathlib.Path(path).read_bytes()[4:], dtype="<f4").reshape(-1, 3) * fake_scale
    n = len(means)
    return GaussianScene.from_arrays(means, np.tile([1.0, 0, 0, 0], (n, 1)), np.full((n, 3), 0.1),
                                     np.full(n, 0.5), np.full((n, 3), 0.5))


FAKE = SplatFormat("fake", "fake test splat", (".fake",), _read_fake, starts_with(b"FAKE"),
                   options=("fake_scale",))


def _write_fake(path, means):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"FAKE" + np.asarray(means, dtype="<f4").tobytes())
    return path


def test_one_table_entry_adds_a_format_everywhere(tmp_path, monkeypatch, capsys):
    """A dry run of adding a format: its entry alone (and its reader) reaches detection, reading
    with its option, hashing, discovery and its precedence, inspect, convert and the help texts;
    the documentation check then asks for its row."""
    monkeypatch.setattr(registry, "FORMATS", registry.FORMATS + (FAKE,))
    means = [[0, 0, 0], [1, 2, 3]]
    path = _write_fake(tmp_path / "x.fake", means)
    assert detect_format(path) == "fake"
    assert detect_format(_write_fake(tmp_path / "disguised.splat", means)) == "fake"  # content wins
    np.testing.assert_array_equal(read_gaussians(path).means, means)
    np.testing.assert_array_equal(read_gaussians(path, fake_scale=2.0).means, np.multiply(means, 2))
    write_ply(random_scene(n=3), tmp_path / "plain.ply")
    assert len(read_gaussians(tmp_path / "plain.ply", fake_scale=2.0)) == 3  # not the PLY reader's option
    with pytest.raises(TypeError, match="unexpected option"):
        read_gaussians(path, fake_sclae=2.0)
    assert gaussian_files(path) == [str(path)]

    scene = tmp_path / "scene"
    _write_fake(scene / "b.fake", means)
    write_ply(random_scene(n=3), scene / "other.ply")
    found = discover(scene)
    assert found.gaussians == str(scene / "b.fake") and found.gaussians_format == "fake"  # before any *.ply
    (scene / "a.splat").write_bytes(bytes(32))
    assert discover(scene).gaussians == str(scene / "a.splat")  # after the formats above it in the table
    _write_fake(scene / "point_cloud" / "iteration_10" / "point_cloud.fake", means)
    assert discover(scene).gaussians.endswith("iteration_10/point_cloud.fake")

    assert main(["inspect", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["format"], summary["format_name"], summary["gaussians"]) == ("fake", "fake test splat", 2)
    assert main(["convert", str(path), str(tmp_path / "out.ply")]) == 0
    assert "from fake test splat" in capsys.readouterr().out
    parser = build_parser()
    for command, places in (("inspect", 1), ("convert", 2)):  # convert: its description and its input
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--help"])
        assert " ".join(capsys.readouterr().out.split()).count(".splat or .fake file") == places
    assert any("fake" in problem for problem in documentation_problems())
