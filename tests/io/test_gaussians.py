"""Reading Gaussians in any format: options, a known format passed on, the files hashed, the
convert command, and a scene stored as .spz built and queried."""

import json
import shutil

import numpy as np
from conftest import random_scene
from scipy.spatial import cKDTree
from splat_files import write_splat, write_spz

from pairgs_ros.cli import main
from pairgs_ros.io.scene import read_ply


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
    assert distance.max() < 1e-3 and np.isin(toy.labels[index], balls).mean() > 0.85  # completion takes some table
