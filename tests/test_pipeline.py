import os

import numpy as np
import pytest

from pairgs_ros.cache import SegmentationModel, cache_path
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.discovery import discover
from pairgs_ros.params import STAGES, PairGSParams
from pairgs_ros.pipeline import build, format_timings, load_cached
from pairgs_ros.query import QueryEngine


def _name_iou(members, toy, name):
    """IoU with the best-matching object of that name (two objects are "red ball")."""
    return max(_label_iou(members, toy.labels, label) for label, n in enumerate(toy.names) if n == name)


def _label_iou(members, labels, label):
    truth = set(np.nonzero(labels == label)[0].tolist())
    members = set(members.tolist())
    return len(truth & members) / len(truth | members)


@pytest.fixture(scope="module")
def built(toy_scene_dir, tmp_path_factory):
    folder, toy = toy_scene_dir
    cache = tmp_path_factory.mktemp("cache")
    return build(folder, cache_dir=str(cache), progress=False), toy, folder, cache


def test_objects_are_tree_nodes(built):
    model, toy, _, _ = built
    tree = model.tree
    assert set(model.timings) == set(STAGES) and model.info["gaussians"] == len(toy.scene)
    for label, name in enumerate(toy.names):
        best = max(_label_iou(tree.members(n), toy.labels, label) for n in range(len(tree)))
        assert best > (0.5 if name == "mug handle" else 0.7), f"{name}: best node IoU {best:.2f}"
    # The handle is a part: a node holds mug and handle, and a node below it the handle alone.
    mug, handle = toy.names.index("green mug"), toy.names.index("mug handle")
    whole = np.isin(toy.labels, [mug, handle])
    parents = [n for n in range(len(tree)) if _label_iou(tree.members(n), whole, True) > 0.7]
    parts = [n for n in range(len(tree)) if _label_iou(tree.members(n), toy.labels, handle) > 0.4]
    assert any(p in tree.ancestors(c) for p in parents for c in parts), "no mug node with a handle node below it"
    assert "total" in format_timings(model)


@pytest.mark.parametrize("text, name", [("red ball", "red ball"), ("a green cup", "green mug"), ("a blue cube", "blue box"),
                                        ("a book", "book"), ("mug handle", "mug handle")])
def test_queries_find_the_object(built, minilm, text, name):
    model, toy, _, _ = built
    result = QueryEngine(model, minilm).query(text)
    assert _name_iou(result.indices, toy, name) > (0.5 if name == "mug handle" else 0.6)
    # The answer is the top-scoring node or an ancestor it was promoted to.
    top = result.alternatives[0].node
    assert len(result.alternatives) == 5 and result.nodes[0] in [top] + model.tree.ancestors(top)


def test_plural_query_finds_both_balls(built, minilm):
    model, toy, _, _ = built
    balls = [label for label, name in enumerate(toy.names) if name == "red ball"]
    result = QueryEngine(model, minilm).query("red balls", mode="plural")
    assert len(result.nodes) >= 2
    found = {max(balls, key=lambda b: _label_iou(model.tree.members(n), toy.labels, b)) for n in result.nodes[:2]}
    assert found == set(balls)
    for ball in balls:
        assert _label_iou(result.indices, toy.labels, ball) > 0.3  # both inside the one selection


def test_plural_query_returns_non_nested_nodes(built, minilm):
    model, _, _, _ = built
    # "objects on the table" would pick the root alone, leaving no pair to check.
    result = QueryEngine(model, minilm).query("red balls", mode="plural", margin=0.2)
    assert len(result.nodes) >= 2
    for i, a in enumerate(result.nodes):
        for b in result.nodes[i + 1:]:
            assert not model.tree.nested(a, b)


def test_model_keeps_each_gaussians_views(built):
    model, toy, folder, cache = built
    seen = model.gaussian_weight
    assert seen.shape == (len(toy.scene),) and seen.dtype == np.float32 and (seen > 0).mean() > 0.95
    centres = np.stack([camera.center for camera in toy.cameras])
    # A weighted mean of camera centres lies within their bounding box, and is zero where unseen.
    inside = (model.view_centres >= centres.min(axis=0) - 1e-4) & (model.view_centres <= centres.max(axis=0) + 1e-4)
    assert inside[seen > 0].all() and (model.view_centres[seen == 0] == 0).all()
    loaded = SegmentationModel.load(cache_path(str(cache), discover(folder), model.params))
    np.testing.assert_array_equal(loaded.gaussian_weight, seen)
    np.testing.assert_array_equal(loaded.view_centres, model.view_centres)


def test_cache_hit_miss_stale_and_corrupt(built):
    model, _, folder, cache = built
    path = cache_path(str(cache), discover(folder), model.params)
    assert os.path.exists(path) and model.info["cache"] == path
    again = build(folder, cache_dir=str(cache), progress=False)
    assert again.key == model.key and again.timings == model.timings  # loaded, not rebuilt
    assert load_cached(folder, cache_dir=str(cache)).key == model.key
    fast = PairGSParams(variant="fast")
    assert cache_path(str(cache), discover(folder), fast) != path
    with pytest.raises(PairGSError, match="no model built"):
        load_cached(folder, fast, cache_dir=str(cache))
    with open(path, "r+b") as handle:  # corrupt
        handle.write(b"garbage")
    with pytest.warns(UserWarning, match="unreadable model cache"):
        rebuilt = build(folder, cache_dir=str(cache), progress=False)
    assert rebuilt.key == model.key and SegmentationModel.load(path).key == model.key


def test_stale_cache_is_rebuilt(copy_toy_scene):
    copy = copy_toy_scene()
    first = build(copy, progress=False)
    assert first.info["cache"].startswith(str(copy / ".pairgs_cache"))
    cameras = (copy / "cameras.json").read_text()
    (copy / "cameras.json").write_text(cameras.replace('"id": 0,', '"id": 100,'))
    with pytest.raises(PairGSError, match="stale"):
        load_cached(copy)
    with pytest.warns(UserWarning, match="stale cache"):
        second = build(copy, progress=False)
    assert second.key != first.key


def test_a_cache_hit_reads_the_splat_file_only_when_it_changed(copy_toy_scene, monkeypatch):
    from pairgs_ros import cache

    copy = copy_toy_scene()
    monkeypatch.setattr(cache, "RACY_S", 0.0)  # the copy is younger than the guard against same-tick writes
    first = build(copy, progress=False)
    read = []
    real = cache._file_sha256
    monkeypatch.setattr(cache, "_file_sha256", lambda path: read.append(path) or real(path))
    assert build(copy, progress=False).timings == first.timings and load_cached(copy).key == first.key
    assert read == []
    ply = copy / "point_cloud" / "iteration_0" / "point_cloud.ply"
    stat = os.stat(ply)
    with open(ply, "r+b") as handle:  # one value changed in place: same size, mtime set back
        handle.seek(-4, os.SEEK_END)
        handle.write(bytes(4))
    os.utime(ply, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    with pytest.raises(PairGSError, match="stale"):
        load_cached(copy)
    assert read == [str(ply)]


@pytest.mark.parametrize("params", [
    PairGSParams(variant="fast"), PairGSParams(index_mode="center"), PairGSParams(use_contribution=False),
    PairGSParams(edge_mode="mutual"), PairGSParams(edge_mode="undirected"), PairGSParams(scale_position=False),
    PairGSParams(clustering="dbscan"), PairGSParams(clustering="hdbscan"),
])
def test_variants_and_ablations_run(toy_scene_dir, params):
    folder, toy = toy_scene_dir
    model = build(folder, params, use_cache=False, progress=False)
    assert len(model.tree) > 0 and model.node_valid.any()
    assert model.tree.n_points == len(toy.scene)


def test_bad_parameters_and_inputs(toy_scene_dir, tmp_path):
    with pytest.raises(PairGSError, match="variant="):
        PairGSParams(variant="slow")
    with pytest.raises(PairGSError, match="theta_min"):
        PairGSParams(theta_min=0.9, theta_max=0.5)
    with pytest.raises(PairGSError, match="unknown PairGS parameter"):
        PairGSParams.from_dict({"kk": 3})
    (tmp_path / "cameras.json").write_text("[]")
    with pytest.raises(PairGSError, match="scene has no point_cloud/iteration_"):
        build(tmp_path)


def test_encoder_dimension_mismatch(built):
    model, _, _, _ = built

    class Fake:
        name, dim = "openclip:ViT-B-16/laion2b_s34b_b88k", 512

    with pytest.raises(PairGSError, match="dimension 384"):
        QueryEngine(model, Fake())


def test_part_evidence_equal_to_the_object_level_changes_nothing(toy_scene_dir):
    # The toy writes the same masks at every SAM level: the part affinity equals the object
    # affinity, min(e, e) = e, and the tree with part evidence is the plain one.
    from pairgs_ros.io.discovery import discover
    from pairgs_ros.pipeline import load_inputs, run_pipeline

    folder, _ = toy_scene_dir
    inputs = load_inputs(discover(folder), part_level=1)
    plain = run_pipeline(inputs, PairGSParams(), device="cpu", progress=False)
    parts = run_pipeline(inputs, PairGSParams(part_levels=4), device="cpu", progress=False)
    np.testing.assert_array_equal(parts.tree.parent, plain.tree.parent)
    np.testing.assert_array_equal(parts.tree.member_index, plain.tree.member_index)
    with pytest.raises(PairGSError, match="part_levels=11: expected at most levels=10"):
        PairGSParams(part_levels=11)
    with pytest.raises(PairGSError, match="part level's masks"):
        run_pipeline(load_inputs(discover(folder)), PairGSParams(part_levels=2), device="cpu", progress=False)


def test_gaussians_no_view_gives_a_mask_are_left_out_of_the_graph():
    from types import SimpleNamespace

    from pairgs_ros.pipeline import _stage_sp

    rng = np.random.default_rng(3)
    n, views = 60, 4
    m_iv = rng.integers(0, 3, (n, views)).astype(np.int16)
    m_iv[:5] = [-1, -2, -1, -2]  # NOISE or INVISIBLE in every view: affinity 0 to anything
    lifted = rng.normal(size=(n, 6)).astype(np.float32)
    stats = SimpleNamespace(m_iv=m_iv, m_center=m_iv.copy(), m_max=m_iv.copy(), lifted=lifted)
    class Scene(SimpleNamespace):
        __len__ = lambda self: len(self.means)  # noqa: E731

    # No camera: every Gaussian lies outside every view, which the error names as the cause.
    inputs = SimpleNamespace(scene=Scene(means=rng.normal(size=(n, 3)).astype(np.float32)), cameras=[])
    _, edges, codes = _stage_sp(inputs, stats, PairGSParams(), "cpu")
    np.testing.assert_array_equal(codes, m_iv)  # peaks and centres agree here: the codes are m_iv
    assert not np.isin(np.concatenate([edges.src, edges.dst]), np.arange(5)).any()
    assert (np.bincount(edges.src, minlength=n)[5:] == PairGSParams().k).all()
    stats.m_iv[5:] = -1
    with pytest.raises(PairGSError, match="only 0 of 60 Gaussians fall inside a mask .*: 60 of 60 Gaussians lie outside"):
        _stage_sp(inputs, stats, PairGSParams(), "cpu")
