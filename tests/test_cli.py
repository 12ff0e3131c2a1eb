import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, random_scene

from pairgs_ros.cli import main
from pairgs_ros.io.features import write_view
from pairgs_ros.io.scene import write_ply


def _inspect_json(capsys, path):
    assert main(["inspect", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_inspect_real_files(capsys, real_data):
    assert _inspect_json(capsys, real_data / "train-1000.ply")["sh_degree"] == 3
    summary = _inspect_json(capsys, real_data / "donut_fused.ply")
    assert summary["gaussians"] == 45624 and summary["sh_degree"] == 0
    summary = _inspect_json(capsys, real_data / "snowmiku_cameras.json")
    assert summary["cameras"] == 97 and summary["resolutions"] == {"3958x2968": 97}
    summary = _inspect_json(capsys, real_data / "snowmiku_colmap_cameras.bin")
    assert summary["cameras"] == 1 and summary["models"] == {"SIMPLE_RADIAL": 1}
    assert main(["inspect", str(real_data / "train-1000.ply")]) == 0
    assert "sh_degree: 3" in capsys.readouterr().out


def test_inspect_scene_folder(tmp_path, capsys):
    write_ply(random_scene(n=20), tmp_path / "point_cloud" / "iteration_10" / "point_cloud.ply")
    cameras = [{"id": i, "img_name": f"v{i}", "width": 16, "height": 12, "position": [0, 0, -3],
                "rotation": np.eye(3).tolist(), "fx": 20, "fy": 20} for i in range(2)]
    (tmp_path / "cameras.json").write_text(json.dumps(cameras))
    segments = np.zeros((4, 6, 8), dtype=np.int32)
    segments[0, :, 4:] = 1
    write_view(tmp_path / "language_features", "v0", segments, np.eye(2, 3))
    summary = _inspect_json(capsys, tmp_path)
    assert summary["kind"] == "scene" and summary["gaussians"] == 20 and summary["cameras"] == 2
    assert summary["feature_views"] == 1 and summary["feature_dim"] == 3
    assert summary["masks_per_view"]["default"]["max"] == 2
    assert summary["unmatched_cameras"] == ["v1"]


def test_truncated_ply_exits_2_with_one_line(tmp_path):
    path = tmp_path / "t.ply"
    write_ply(random_scene(n=100), path)
    path.write_bytes(path.read_bytes()[:2000])
    pairgs = os.path.join(os.path.dirname(sys.executable), "pairgs")
    result = subprocess.run([pairgs, "inspect", str(path)], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert result.stderr.startswith(f"error: {path}: ") and "Traceback" not in result.stderr


@pytest.mark.parametrize("name", ["missing.ply", "x.txt"])
def test_inspect_bad_paths(tmp_path, capsys, name):
    if name == "x.txt":
        (tmp_path / name).write_text("hi")
    assert main(["inspect", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def test_build_query_tree_commands(toy_scene_dir, tmp_path, capsys):
    from PIL import Image

    from pairgs_ros.io.scene import read_ply

    folder, toy = toy_scene_dir
    cache = str(tmp_path / "cache")
    assert main(["query", str(folder), "red ball", "--cache-dir", cache]) == 2
    assert "run 'pairgs build' first" in capsys.readouterr().err
    assert main(["build", str(folder), "--cache-dir", cache]) == 0
    out = capsys.readouterr().out
    assert "total" in out and "tree nodes" in out
    args = ["query", str(folder), "red ball", "--cache-dir", cache, "--json", "--out", str(tmp_path / "t.ply"),
            "--png", str(tmp_path / "o.png"), "--view", toy.cameras[3].name]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["points"] > 0 and len(result["alternatives"]) == 5
    selected = read_ply(tmp_path / "t.ply")
    balls = [label for label, name in enumerate(toy.names) if name == "red ball"]
    assert len(selected) == result["points"] and 0 < result["points"] <= result["selected"]
    np.testing.assert_allclose(np.linalg.norm(selected.normals, axis=1), 1, atol=1e-5)  # oriented normals
    on_balls = np.mean(np.isin(selected.means.view([("", "f4")] * 3), toy.scene.means[np.isin(toy.labels, balls)].view(
        [("", "f4")] * 3)))
    assert on_balls > 0.85 and result["completed"]["added"] > 0  # completion takes a few of the toy table's
    picture = np.asarray(Image.open(tmp_path / "o.png"))
    assert picture.shape == (120 + 18, 160, 3)  # the overlay and its caption: query, score, points
    assert picture[120:].max() > 150 and picture[120:, -3:].max() < 100  # text, within the width
    assert main(args + ["--no-complete"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main(args + ["--no-complete", "--no-centring"]) == 0  # scored on the features as built
    assert json.loads(capsys.readouterr().out)["match_score"] != plain["match_score"]
    assert main(args + ["--no-complete"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert plain["completed"] is None and plain["selected"] == plain["points"] + plain["dropped"]["unseen"]
    assert main(args[:2] + ["a purple elephant"] + args[3:]) == 0
    capsys.readouterr()
    empty = np.asarray(Image.open(tmp_path / "o.png"))
    assert not np.array_equal(empty[120:], picture[120:])  # another caption
    assert main(args + ["--max-points", "50", "--voxel", "0.002", "--outlier-k", "8"]) == 0
    cleaned = json.loads(capsys.readouterr().out)
    assert cleaned["points"] == len(read_ply(tmp_path / "t.ply")) == 50
    assert set(cleaned["dropped"]) == {"unseen", "outliers", "voxel", "max_points"}
    assert main(args + ["--voxel", "-1"]) == 2
    assert "target_voxel=-1.0: expected a number >= 0" in capsys.readouterr().err
    assert main(["tree", str(folder), "--cache-dir", cache, "--png", str(tmp_path / "tree.png")]) == 0
    assert "top-level clusters" in capsys.readouterr().out and (tmp_path / "tree.png").exists()
    assert main(["query", str(folder), "   ", "--cache-dir", cache]) == 2
    assert capsys.readouterr().err.strip() == "error: query is empty"
    assert main(["query", str(folder), "x", "--cache-dir", cache, "--view", "nope", "--png", "p.png"]) == 2
    assert "no camera named 'nope'" in capsys.readouterr().err
    assert main(["build", str(folder), "--param", "k=0", "--cache-dir", cache]) == 2
    assert "parameter k=0: expected an integer >= 1" in capsys.readouterr().err


def test_a_scene_remembers_its_parameters_and_answers_many_queries(toy_scene_dir, tmp_path, capsys):
    folder, _ = toy_scene_dir
    cache = ["--cache-dir", str(tmp_path / "cache")]
    assert main(["models", str(folder), *cache]) == 0
    assert "no model built" in capsys.readouterr().out
    assert main(["build", str(folder), "--param", "tau_iou=0.05", *cache]) == 0
    capsys.readouterr()
    assert main(["tree", str(folder), *cache]) == 0  # no need to repeat tau_iou
    assert "top-level clusters" in capsys.readouterr().out
    assert main(["models", str(folder), *cache]) == 0
    listed = capsys.readouterr().out
    assert "tau_iou=0.05" in listed and "MB" in listed and "(newest: used without flags)" in listed
    # explicit flags win over the remembered ones; the message names what differs
    assert main(["query", str(folder), "red ball", "--param", "k=5", *cache]) == 2
    err = capsys.readouterr().err
    assert "no model built for these parameters; the 1 built differ in: k=10 (asked 5)" in err
    (tmp_path / "queries.txt").write_text('a white mug\n\n{"text": "red balls", "mode": "plural"}\n')
    assert main(["query", str(folder), "red ball", "a purple elephant", "--queries", str(tmp_path / "queries.txt"),
                 *cache]) == 0
    answers = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [a["query"] for a in answers] == ["red ball", "a purple elephant", "a white mug", "red balls"]
    assert answers[0]["points"] > 0 and answers[1]["points"] == 0 and answers[3]["mode"] == "plural"
    assert main(["query", str(folder), "a", "b", "--out", str(tmp_path / "t.ply"), *cache]) == 2
    assert "--out and --png take one query, not 2" in capsys.readouterr().err


def test_build_shows_a_bar_over_its_stages_on_a_terminal(toy_scene_dir, tmp_path, capsys, monkeypatch):
    import re

    folder, _ = toy_scene_dir
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["build", str(folder), "--cache-dir", str(tmp_path / "cache"), "--param", "k=8"]) == 0
    err = capsys.readouterr().err
    shown = re.findall(r"build: ([a-zA-Z ]+): (\d)/5 stages", err)  # each redraw of the bar
    said = list(dict.fromkeys(shown))
    assert said == [("looking up the cached model", "0"), ("reading the inputs", "0")] + [
        (f"stage {s}", str(k)) for k, s in enumerate(("IN", "SP", "PA", "HC", "SR"))] + [("done", "5")], said
    assert "IN: rasterize views" in err and "SR: refine levels" in err  # the stages' own bars
    assert main(["build", str(folder), "--cache-dir", str(tmp_path / "cache"), "--param", "k=8"]) == 0
    assert "build: done: 5/5 stages" in capsys.readouterr().err  # from the cache
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)
    assert main(["build", str(folder), "--cache-dir", str(tmp_path / "cache"), "--param", "k=8"]) == 0
    assert "build:" not in capsys.readouterr().err  # no bar in a log file


def test_masks_draws_a_views_four_levels_over_its_image(copy_toy_scene, tmp_path, capsys):
    from PIL import Image

    from pairgs_ros.io.features import read_language_features

    folder = copy_toy_scene()
    view = read_language_features(folder / "language_features").views[2]
    segments = np.asarray(view.segments)
    assert main(["masks", str(folder), "--view", view.stem + ".png", "--png", str(tmp_path / "m.png")]) == 0
    counts = "/".join(str(len(np.unique(level[level >= 0]))) for level in segments)
    assert capsys.readouterr().out.strip() == f"wrote {tmp_path / 'm.png'}: view {view.stem!r}, masks per level " \
                                               f"(default/s/m/l): {counts}"
    sheet = np.asarray(Image.open(tmp_path / "m.png"))
    height, width = segments.shape[1:]
    assert sheet.shape == (2 * (height + 18), 2 * width, 3)
    tiles = [sheet[r * (height + 18):r * (height + 18) + height, c * width:(c + 1) * width]
             for r in (0, 1) for c in (0, 1)]
    for tile, level in zip(tiles, segments):
        assert np.all(tile[level < 0] == 38) and np.any(tile[level >= 0] != 38)  # grey where no mask
    (folder / "images").mkdir()
    Image.new("RGB", (width * 2, height * 2), (200, 10, 10)).save(folder / "images" / f"{view.stem}.jpg")
    assert main(["masks", str(folder), "--view", view.stem, "--png", str(tmp_path / "m.png")]) == 0
    tile = np.asarray(Image.open(tmp_path / "m.png"))[:height, :width].astype(int)
    assert np.abs(tile[segments[0] < 0] - [200, 10, 10]).max() <= 3  # the photo, at the masks' size
    assert main(["masks", str(folder), "--view", "nope", "--png", str(tmp_path / "m.png")]) == 2
    assert "no view 'nope' (the 20 views are" in capsys.readouterr().err
