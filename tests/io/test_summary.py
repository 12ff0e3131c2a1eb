"""``pairgs inspect``'s summaries look at each file once: discovery tells the formats, the
readers take them."""

import collections
import json
import shutil

import numpy as np
import pytest
from conftest import random_scene

from pairgs_ros.io.cameras import reader
from pairgs_ros.io.formats import sniff
from pairgs_ros.io.scene import write_ply
from pairgs_ros.io.summary import format_summary, summarize_path


@pytest.fixture
def sniffed(monkeypatch):
    """How often each path was sniffed: its PLY header read, tested as a SOG meta.json or as a
    nerfstudio transforms.json."""
    counts = collections.Counter()
    for module, name in ((sniff, "read_ply_header"), (sniff, "is_sog_meta"), (reader, "is_transforms_json")):
        def counted(path, _original=getattr(module, name)):
            counts[str(path)] += 1
            return _original(path)
        monkeypatch.setattr(module, name, counted)
    return counts


def test_a_ply_and_transforms_scene_is_sniffed_once_per_file(tmp_path, sniffed):
    write_ply(random_scene(n=6), tmp_path / "point_cloud.ply")
    frame = {"file_path": "images/a.png", "transform_matrix": np.eye(4).tolist()}
    (tmp_path / "transforms.json").write_text(json.dumps({"fl_x": 50, "fl_y": 50, "w": 64, "h": 48,
                                                          "frames": [frame]}))
    summary = summarize_path(tmp_path)
    assert (summary["format"], summary["gaussians"], summary["cameras"]) == ("ply", 6, 1)
    assert summary["files"]["gaussians"] == str(tmp_path / "point_cloud.ply")
    assert sniffed[str(tmp_path / "point_cloud.ply")] == sniffed[str(tmp_path / "transforms.json")] == 1
    assert set(sniffed.values()) == {1}  # (and the folder's own meta.json looked for once: is it a SOG?)


def test_a_sog_scene_is_sniffed_once(real_data, tmp_path, sniffed):
    shutil.copytree(real_data / "playbot_lod3_sog", tmp_path / "sog")
    summary = summarize_path(tmp_path)
    assert (summary["format"], summary["gaussians"]) == ("sog", 31000)
    assert sniffed[str(tmp_path / "sog" / "meta.json")] == 1


def test_a_splat_file_is_sniffed_once(tmp_path, sniffed):
    path = tmp_path / "scene.ply"
    write_ply(random_scene(n=3), path)
    assert summarize_path(path)["format_name"] == "INRIA 3DGS PLY"
    assert sniffed == {str(path): 1}


def test_stats_add_the_shape_object_only_when_asked(tmp_path):
    path = tmp_path / "scene.ply"
    write_ply(random_scene(n=50), path)
    assert "shape" not in summarize_path(path)
    summary = summarize_path(path, stats=True)
    assert summary["shape"]["knn_queries"] == 50 and len(summary["shape"]["opacity"]["q10_q50_q90"]) == 3
    text = format_summary(summary)
    assert "\n  shape:\n    extent: " in text and "    log_anisotropy: q10_q50_q90=[" in text
