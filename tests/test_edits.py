"""Scene edits: the log's file, removals and moves applied to a scene and its model (no rebuild),
and load_scene serving the edited scene after a restart."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pairgs_ros.answer import load_scene
from pairgs_ros.completion import in_valid_node
from pairgs_ros.edits import STALE_FRACTION, Edit, EditLog, apply_edits, edits_path, scene_motion
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.discovery import discover
from pairgs_ros.transform import Sim3


@pytest.fixture(scope="module")
def loaded(toy_scene_dir, tmp_path_factory):
    folder, toy = toy_scene_dir
    cache = tmp_path_factory.mktemp("edits_cache")
    return load_scene(folder, text_encoder="minilm", cache_dir=str(cache)), toy


def _selection(loaded, text):
    answer = loaded.answer(text)
    return loaded.original[answer.result.indices]


def test_removed_target_is_answered_as_removed_and_gone_from_the_background(loaded):
    loaded, toy = loaded
    mug = loaded.original[loaded.answer("mug").claimed]
    assert len(mug) and loaded.answer("mug").result.match
    edited = loaded.with_edits(loaded.edits.added(Edit("remove", mug, what="mug")))
    assert len(edited.scene) == len(toy.scene) - len(mug)
    assert not np.isin(edited.original, mug).any()
    # the toy's box shares the mug's masks in a quarter of the views: asked on the edited model
    # alone, "mug" would get the box; the scene as built says the mug was removed
    for text in ("mug", "the coffee mug", "mugs"):
        answer = edited.answer(text)
        assert not answer.result.match and not len(answer.target_points) and not len(answer.claimed)
        assert answer.empty_reason == answer.result.reason
        assert answer.result.reason.startswith("removed from the scene: ")
        assert answer.result.reason.endswith(" Gaussians went with edit 1 (remove 'mug')")
    np.testing.assert_array_equal(np.sort(edited.answer("mug").background_points, axis=0),
                                  np.sort(toy.scene.means[np.setdiff1d(np.arange(len(toy.scene)), mug)], axis=0))
    for text in ("blue box", "book", "red balls"):  # the others are answered as before
        np.testing.assert_array_equal(_selection(edited, text), _selection(loaded, text))
        np.testing.assert_array_equal(edited.original[edited.answer(text).claimed], loaded.answer(text).claimed)
    assert edited.summary()["edits"] == {"edits": 1, "removed": len(mug), "moved": 0}
    assert edited.with_edits(EditLog(len(toy.scene))).answer("mug").result.match  # undone


def test_a_second_instance_answers_once_the_first_is_removed(loaded):
    loaded, _ = loaded
    first = loaded.answer("red ball")
    plural = loaded.answer("red balls")
    assert len(first.result.nodes) == 1 and len(plural.result.nodes) == 2
    edited = loaded.with_edits(loaded.edits.added(Edit("remove", first.claimed, what="red ball")))
    second = edited.answer("red ball")  # the other ball scores within the plural margin of the first
    assert second.result.match and second.result.nodes != first.result.nodes
    assert not np.isin(edited.original[second.claimed], first.claimed).any()
    left = edited.answer("red balls")  # the plural keeps the instance still there, labelled 0
    assert left.result.nodes == second.result.nodes and set(left.target_instances) == {0}
    np.testing.assert_array_equal(edited.original[left.split.target], edited.original[second.split.target])
    # what the answer says of its node and of the others describes the scene as it is now
    assert plural.result.nodes[0] == first.result.nodes[0]  # the removed instance led the plural
    assert left.result.match_score == loaded.engine.absent_check("red balls", left.result.nodes[0])[0]
    assert first.result.nodes[0] not in [c.node for c in left.result.alternatives]


def test_an_edited_scene_encodes_nothing_its_scene_has_encoded(loaded, monkeypatch):
    loaded, _ = loaded
    mug = loaded.answer("mug")
    edited = loaded.with_edits(loaded.edits.added(Edit("remove", mug.claimed, what="mug")))
    encoder = loaded.engine.encoder
    calls = []
    encode = type(encoder).encode
    monkeypatch.setattr(type(encoder), "encode", lambda self, texts: calls.extend(texts) or encode(self, texts))
    assert not edited.answer("mug").result.match  # the edited model's engine is asked too
    assert edited.engine is not loaded.engine and calls == []


def test_an_edited_scene_scores_its_remaining_nodes_as_the_scene_built(loaded):
    """The answer path compares the edited engine's scores with the built one's (a second
    instance within the margin): both centre on the built scene's mean."""
    loaded, _ = loaded
    edited = loaded.with_edits(loaded.edits.added(Edit("remove", loaded.answer("mug").claimed, what="mug")))
    built, after = loaded.engine, edited.engine
    still = after.model.node_valid
    assert still.sum() < built.model.node_valid.sum()
    np.testing.assert_array_equal(after.mean, built.mean)
    np.testing.assert_allclose(after.cosines("blue box")[still], built.cosines("blue box")[still], atol=1e-6)


def test_an_engine_shares_embeddings_only_with_an_engine_of_its_encoder(loaded):
    from pairgs_ros.encoders import make_encoder
    from pairgs_ros.query import QueryEngine

    loaded, _ = loaded
    other = make_encoder(loaded.engine.encoder.name)
    with pytest.raises(PairGSError, match="only with an engine of the same encoder"):
        QueryEngine(loaded.model, other, shared=loaded.engine)


def test_a_query_the_edits_do_not_touch_is_selected_once(loaded, monkeypatch):
    from pairgs_ros.query import QueryEngine

    loaded, _ = loaded
    calls = []
    query = QueryEngine.query
    monkeypatch.setattr(QueryEngine, "query", lambda self, *args, **kwargs: calls.append(1) or query(self, *args,
                                                                                                       **kwargs))
    loaded.answer("book")
    assert len(calls) == 1
    edited = loaded.with_edits(loaded.edits.added(Edit("remove", loaded.answer("mug").claimed, what="mug")))
    calls.clear()
    edited.answer("book")
    assert len(calls) == 1


def test_stale_nodes_stop_answering(loaded):
    loaded, _ = loaded
    tree = loaded.model.tree
    node = int(np.argmax(tree.size()))
    members = tree.members(node)
    lost = members[: int(np.ceil(len(members) * STALE_FRACTION)) + 1]
    _, model, _ = apply_edits(loaded.scene, loaded.model, EditLog(len(loaded.scene), (Edit("remove", lost),)))
    assert not model.node_valid[node] and not model.node_features[node].any()
    kept = members[:1]
    _, model, _ = apply_edits(loaded.scene, loaded.model, EditLog(len(loaded.scene), (Edit("remove", kept),)))
    assert model.node_valid[node] == loaded.model.node_valid[node]
    assert model.tree.size(node) == len(members) - 1 and model.tree.n_points == len(loaded.scene) - 1


def test_completion_finds_the_nearest_members_anew_in_the_edited_scene(loaded):
    loaded, _ = loaded
    tree, graph = loaded.model.tree, loaded.model.completion
    node = int(np.argmax(np.where(loaded.model.node_valid, tree.size(), 0)))
    members = tree.members(node)
    lost = members[: int(np.ceil(len(members) * STALE_FRACTION)) + 1]
    moved = graph.loose[:50]
    log = EditLog(len(loaded.scene), (Edit("remove", lost), Edit("move", moved, (0.0, 0.0, 0.0, 1.0), (0.2, 0, 0))))
    scene, model, original = apply_edits(loaded.scene, loaded.model, log)
    answering = np.flatnonzero(in_valid_node(model.tree, model.node_valid))
    # the node that stopped answering held some loose Gaussians' nearest members; none is left
    assert np.isin(graph.neighbours, original[np.setdiff1d(model.tree.members(node), answering)]).any()
    done = model.completion
    assert np.isin(done.neighbours, answering).all()  # and every row is full again
    for row in (0, 1, len(done.loose) - 1):  # moved, and one far from the moves
        gaps = np.linalg.norm(scene.means[answering] - scene.means[done.loose[row]], axis=1)
        assert done.neighbours[row, 0] == answering[np.argmin(gaps)]


def test_move_is_rigid_and_keeps_normals_facing_their_views(loaded):
    loaded, toy = loaded
    book = _selection(loaded, "book")
    rotation = Rotation.from_euler("z", 90, degrees=True)
    edit = Edit("move", book, tuple(rotation.as_quat()), (0.5, 0.0, 0.1), what="book")
    edited = loaded.with_edits(loaded.edits.added(edit))
    np.testing.assert_allclose(edited.scene.means[book], rotation.apply(toy.scene.means[book]) + [0.5, 0, 0.1],
                               atol=1e-5)
    np.testing.assert_allclose(edited.normals[book], rotation.apply(loaded.normals[book]), atol=1e-4)
    others = np.setdiff1d(np.arange(len(toy.scene)), book)
    np.testing.assert_array_equal(edited.scene.means[others], toy.scene.means[others])
    moved = edited.answer("book").target_points
    assert np.linalg.norm(moved.mean(axis=0) - loaded.answer("book").target_points.mean(axis=0)) > 0.3


def test_scene_motion_is_the_frame_motion_seen_in_scene_coordinates():
    sim3 = Sim3(2.0, Rotation.from_euler("x", 30, degrees=True).as_quat(), (1.0, -2.0, 0.5))
    frame_rotation, frame_translation = Rotation.from_euler("y", 40, degrees=True), np.array([0.3, 0.1, -0.2])
    rotation, translation = scene_motion(sim3, frame_rotation.as_quat(), frame_translation)
    points = np.random.default_rng(0).normal(size=(20, 3))
    in_frame = frame_rotation.apply(sim3.apply(points).astype(np.float64)) + frame_translation
    np.testing.assert_allclose(sim3.apply(Rotation.from_quat(rotation).apply(points) + translation), in_frame,
                               atol=1e-5)


def test_log_survives_a_restart_and_is_checked(toy_scene_dir, tmp_path, loaded):
    folder, toy = toy_scene_dir
    first, _ = loaded
    book = _selection(first, "book")
    path = edits_path(str(tmp_path), discover(folder))
    EditLog(len(toy.scene), (Edit("remove", book, what="book"),)).save(path)
    assert json.loads(open(path).read())["edits"][0] == {"kind": "remove", "what": "book", "indices": book.tolist()}
    restarted = load_scene(folder, text_encoder="minilm", cache_dir=str(tmp_path))
    assert len(restarted.scene) == len(toy.scene) - len(book) and not restarted.answer("book").result.match
    assert len(load_scene(folder, text_encoder="minilm", cache_dir=str(tmp_path), edits=False).scene) == len(toy.scene)
    EditLog(len(toy.scene) + 1).save(path)
    with pytest.raises(PairGSError, match=r"edits-.*\.json.*made for a scene of 15001 Gaussians, this one has 15000"):
        EditLog.load(path, len(toy.scene))
    with open(path, "w") as handle:
        handle.write("{not json")
    with pytest.raises(PairGSError, match="unreadable edit log"):
        EditLog.load(path, len(toy.scene))


@pytest.mark.parametrize("edit, message", [
    (dict(kind="paint", indices=[0]), "edit kind must be one of remove, move"),
    (dict(kind="move", indices=[0], rotation=(0, 0, 0, 0)), "rotation must be a non-zero quaternion"),
    (dict(kind="move", indices=[0], translation=(0, float("nan"), 0)), "translation must be 3 finite numbers"),
])
def test_bad_edits_are_one_line_errors(edit, message):
    with pytest.raises(PairGSError, match=message):
        Edit(**edit)


def test_indices_outside_the_scene_are_refused():
    with pytest.raises(PairGSError, match=r"edit indices must lie in 0\.\.9"):
        EditLog(10, (Edit("remove", [3, 10]),))
