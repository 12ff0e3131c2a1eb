import json

import numpy as np
import pytest

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.features import read_language_features
from pairgs_ros.io.scene import read_ply
from pairgs_ros.synthetic.options import SynthOptions
from pairgs_ros.synthetic.tabletop import generate

SMALL = SynthOptions(n_gaussians=12000, train_views=6, eval_views=2, width=96, height=72)


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory, minilm):
    folder = tmp_path_factory.mktemp("synth") / "scene"
    summary = generate(folder, seed=3, options=SMALL, encoder=minilm)
    return folder, summary


def test_layout_and_ground_truth(synth_dir):
    folder, summary = synth_dir
    scene = read_ply(folder / "point_cloud" / "iteration_0" / "point_cloud.ply")
    assert len(scene) == summary["gaussians"] == 12000
    gt = np.load(folder / "gt" / "gaussians.npz", allow_pickle=False)
    entities = json.loads((folder / "gt" / "entities.json").read_text())
    names = {e["name"] for e in entities}
    assert {"mug handle", "duck head", "camera strap", "camera lens", "camera body"} <= names
    assert gt["noise"].sum() == summary["noise"] > 0
    assert (gt["entity"][~gt["noise"]] >= 0).all() and gt["entity"].max() < len(entities)
    parts = [e for e in entities if e["parent"] >= 0]
    for part in parts:  # a part's Gaussians belong to its parent object
        assert (gt["object"][gt["entity"] == part["id"]] == part["parent"]).all()
    # Noise Gaussians are larger and semi-transparent.
    assert scene.opacities[gt["noise"]].max() < 0.5 and scene.opacities[~gt["noise"]].min() > 0.8
    eval_maps = np.load(folder / "gt" / "eval_0000.npz", allow_pickle=False)
    assert eval_maps["object"].shape == (72, 96) and (eval_maps["object"] >= 0).mean() > 0.3


def test_language_features_and_queries(synth_dir, minilm):
    folder, _ = synth_dir
    features = read_language_features(folder / "language_features")
    assert len(features.views) == 6 and features.dim == 384 and features.encoder == minilm.name
    default, parts = features.views[0].level(0), features.views[0].level(1)
    assert parts.n_masks >= default.n_masks  # level s splits the parts off
    queries = json.loads((folder / "queries.json").read_text())
    assert {q["kind"] for q in queries} == {"object", "part", "paraphrase", "plural", "absent"}
    names = {e["name"] for e in json.loads((folder / "gt" / "entities.json").read_text())}
    absent = [q for q in queries if q["kind"] == "absent"]
    assert len(absent) == 10 and all(q["targets"] == [] and q["text"] not in names for q in absent)
    captions = {c for e in json.loads((folder / "gt" / "entities.json").read_text()) for c in e["captions"]}
    assert all(q["text"] not in captions for q in queries if q["kind"] == "paraphrase")


def test_object_subset(tmp_path, minilm):
    options = SynthOptions(n_gaussians=10000, train_views=3, eval_views=1, width=64, height=48,
                           objects=("mug", "camera"))
    generate(tmp_path / "s", seed=0, options=options, encoder=minilm)
    queries = json.loads((tmp_path / "s" / "queries.json").read_text())
    assert {q["text"] for q in queries if q["kind"] in ("object", "part")} == {
        "mug", "mug handle", "camera", "camera body", "camera lens", "camera strap"}
    gt = np.load(tmp_path / "s" / "gt" / "gaussians.npz")
    entities = {e["name"]: e["id"] for e in json.loads((tmp_path / "s" / "gt" / "entities.json").read_text())}
    assert entities["duck"] not in set(gt["object"].tolist())


def test_deterministic_for_a_seed(synth_dir, tmp_path, minilm):
    folder, _ = synth_dir
    again = tmp_path / "again"
    generate(again, seed=3, options=SMALL, encoder=minilm)
    for relative in ("point_cloud/iteration_0/point_cloud.ply", "language_features/train_0000_s.npy",
                     "gt/gaussians.npz", "queries.json"):
        assert (folder / relative).read_bytes() == (again / relative).read_bytes(), relative


def test_bad_input(synth_dir, capsys):
    folder, _ = synth_dir
    with pytest.raises(PairGSError, match="exists"):
        generate(folder, seed=3, options=SMALL)
    with pytest.raises(PairGSError, match="seed"):
        generate(folder.parent / "other", seed=-1, options=SMALL)
    assert main(["synth", str(folder), "--size", "12000"]) == 2
    assert "--force" in capsys.readouterr().err
