import numpy as np
import pytest

from pairgs_ros.node_scores import score_nodes
from pairgs_ros.parts import PART_TIE, modifier_lead
from pairgs_ros.query import contrast
from query_engines import flat_engine, scene_engine


def test_a_part_the_tree_has_no_node_for_is_answered_with_nothing_and_why(minilm):
    # Roots "a mug" {0..3} and "a camera" {4..7}, under the camera "camera body" {4, 5}; one
    # more root "teddy bear" {8, 9}. Node features are the captions' embeddings.
    engine = scene_engine(minilm, [-1, -1, 1, -1], [[0, 1, 2, 3], [4, 5, 6, 7], [4, 5], [8, 9]],
                           minilm.encode(["a mug", "a camera", "camera body", "teddy bear"]))
    handle = engine.query("mug handle")
    # match False: the scene holds nothing the phrase names, and the evaluation counts it so.
    assert handle.nodes == [] and len(handle.indices) == 0 and not handle.match and handle.part_missing
    assert "no tree node for 'mug handle' apart from 'mug'" in handle.reason
    assert engine.query("mug handle", check_parts=False).nodes == [0]
    assert engine.query("camera body").nodes == [2]  # the part has its node: it scores above "camera"
    assert engine.query("teddy bear").nodes == [3] and engine.query("a mug").nodes == [0]


def test_the_part_check_calls_a_tie_for_the_phrase(minilm):
    """An object named by a compound ("lego brick") whose node scores its modifier a hair above
    the phrase (CLIP's cosines differ by thousandths there) is answered; a phrase whose node is
    clearly what its modifier names is not."""
    lego, brick, tray, duck = minilm.encode(["lego", "lego brick", "a tray", "a duck"])
    tied = 1.01 * lego + brick
    engine = flat_engine(minilm, [tied / np.linalg.norm(tied), tray, duck])
    assert engine.query("lego brick").nodes == [0]
    features = engine.features
    assert features[0] @ lego > features[0] @ brick  # the modifier does score higher: a tie, not a win
    # Scored by relevancy, the check still compares cosines with the phrase's cosine contrast.
    assert engine.query("lego brick", relevancy=True).nodes == [0]
    mug = flat_engine(minilm, minilm.encode(["a mug", "a tray", "a duck"]))
    assert all(mug.query("mug handle", relevancy=r).nodes == [] for r in (False, True))


def test_a_part_promoted_to_its_object_is_answered_by_its_own_node(minilm):
    """The handle's node (2) scores within the promotion's tolerance of the mug (0), but the mug
    node is what "mug" names: the part check would empty the promoted answer, so the handle's
    own node answers."""
    mug, handle, tray, duck, book = minilm.encode(["a mug", "mug handle", "a tray", "a duck", "a book"])
    whole = mug + 0.1 * handle
    features = np.stack([whole / np.linalg.norm(whole), mug, handle, tray, duck, book]).astype(np.float32)
    engine = scene_engine(minilm, [-1, 0, 0, -1, -1, -1],
                           [[0, 1, 2, 3, 4, 5], [0, 1, 2, 3], [4, 5], [6, 7], [8, 9], [10, 11]], features)
    assert engine.query("mug handle", check_parts=False).nodes == [0]  # promoted to the mug
    answer = engine.query("mug handle")
    # its own node, not the search below the mug (which reports a part score)
    assert answer.nodes == [2] and answer.match and not answer.part_missing and answer.part_score is None


def test_a_part_below_its_object_is_found_by_what_sets_it_apart_from_the_object(minilm):
    """The head's node (1, a third of the duck) holds the duck's feature, the head's direction and
    much noise of its few views: the phrase scores it below the duck (0), which "duck" names, so
    the check alone would answer nothing. Less the duck's feature it leans towards "duck head"
    less "duck", and it answers; a one-Gaussian fragment (2) leaning as much holds too little of
    the duck to be its part."""
    duck, modifier, phrase, book, lamp, tray, mug = minilm.encode(
        ["a duck", "duck", "duck head", "a book", "a green lamp", "a tray", "a mug"])
    direction = (phrase - modifier) / np.linalg.norm(phrase - modifier)

    def unit(x):
        return x / np.linalg.norm(x)

    def noise(x):
        return unit(x - (x @ direction) * direction)

    features = np.stack([duck, unit(duck + 0.3 * direction + 1.5 * noise(book)),
                         unit(duck + 0.6 * direction + 2.0 * noise(lamp)), tray, mug])
    engine = scene_engine(minilm, [-1, 0, 0, -1, -1],
                           [list(range(20)), list(range(14, 20)), [0], [20, 21, 22, 23], [24, 25, 26, 27]], features)
    cosines = engine.cosines("duck head")
    assert cosines[1] < cosines[0] and engine.query("duck head", check_parts=False).nodes == [0]
    head = engine.query("duck head")
    assert head.nodes == [1] and head.match and not head.part_missing and head.indices.tolist() == list(range(14, 20))
    assert engine.query("mug handle").part_missing  # the mug has no node below it


def _duck(minilm, children):
    """An engine on "a duck" {0..99} with children (members, lean): each child's feature is the
    duck's, ``lean`` along "duck head" less "duck" and much noise of a book across it."""
    duck, modifier, phrase, book = minilm.encode(["a duck", "duck", "duck head", "a book"])
    direction = (phrase - modifier) / np.linalg.norm(phrase - modifier)
    noise = book - (book @ direction) * direction
    rows = [duck] + [duck + lean * direction + 1.5 * noise / np.linalg.norm(noise) for _, lean in children]
    features = np.stack([row / np.linalg.norm(row) for row in rows])
    return scene_engine(minilm, [-1] + [0] * len(children), [list(range(100))] + [m for m, _ in children], features)


def test_the_part_below_its_object_holds_a_share_of_it_and_reaches_the_floor(minilm):
    def head(children, **kwargs):
        return _duck(minilm, children).query("duck head", **kwargs)

    # part scores 0.22 and 0.15 (centred): the first answers, the second is not the head
    assert head([(list(range(70, 100)), 0.05)]).nodes == [1]
    missing = head([(list(range(70, 100)), -0.05)])
    assert missing.part_missing and missing.nodes == [] and 0.14 < missing.part_score < 0.16
    assert "best part score 0.149 below it < 0.2" in missing.reason
    # 0.184 centred, 0.201 on the features as built: the search reads the features the query scores
    assert head([(list(range(70, 100)), 0.0)]).part_missing
    assert head([(list(range(70, 100)), 0.0)], centred=False).nodes == [1]
    # a tenth of the duck at least, and at most 0.6 of it: the rest is the duck less a few Gaussians
    assert head([(list(range(91, 100)), 0.1)]).part_missing and head([(list(range(89, 100)), 0.1)]).nodes == [1]
    near = head([(list(range(5, 100)), 0.1)])
    assert near.part_missing and "no node below it holds 10%–60% of it" in near.reason
    assert head([(list(range(45, 100)), 0.1)]).nodes == [1]


def test_the_part_found_below_is_scored_and_checked_as_any_answer(minilm):
    engine = _duck(minilm, [(list(range(70, 100)), 0.1)])
    found = engine.query("duck head")
    assert found.nodes == [1] and found.part_score == pytest.approx(0.253, abs=1e-3)
    assert found.score == pytest.approx(engine.cosines("duck head")[1])
    assert found.match_score == pytest.approx(engine.absent_check("duck head", 1)[0])
    assert found.to_dict()["part_score"] == found.part_score
    # under relevancy the part's score is a relevancy, as the alternatives' are
    relevant = engine.query("duck head", relevancy=True)
    expected = score_nodes(engine.features, engine.model.node_valid, minilm.encode(["duck head"])[0], engine.negatives)
    assert relevant.nodes == [1] and relevant.score == pytest.approx(expected[1])
    assert relevant.alternatives[0].score == pytest.approx(expected.max())
    # min_score holds for the part: the duck passes it, its head does not
    cosines = engine.cosines("duck head")
    assert cosines[1] + 0.01 < cosines[0]
    refused = engine.query("duck head", min_score=float(cosines[1]) + 0.01)
    assert refused.part_missing and "min_score" in refused.reason


def test_a_plural_part_is_looked_for_below_the_one_object_its_modifier_selects(minilm):
    """Two ducks with a head each: "duck heads" answers the head of the duck "duck" selects."""
    duck, head = _duck(minilm, [(list(range(70, 100)), 0.1)]).raw_features[:2]
    engine = scene_engine(minilm, [-1, 0, -1, 2], [list(range(100)), list(range(70, 100)),
                                                    list(range(100, 200)), list(range(170, 200))],
                           [duck, head, duck, head])
    answer = engine.query("duck heads")
    assert answer.mode == "plural" and answer.nodes in ([1], [3]), answer


def _camera(minilm, lean):
    """An engine on "a camera" {0..99}, its feature tied between "camera" and "camera lens", with
    one child {70..99} whose feature leans ``lean`` along "camera lens" less "camera"."""
    camera, lens, book = minilm.encode(["camera", "camera lens", "a book"])
    direction = (lens - camera) / np.linalg.norm(lens - camera)
    noise = book - (book @ direction) * direction
    tied = 2.5 * camera + lens
    child = tied / np.linalg.norm(tied) + lean * direction + noise / np.linalg.norm(noise)
    features = np.stack([row / np.linalg.norm(row) for row in (tied, child)])
    return scene_engine(minilm, [-1, 0], [list(range(100)), list(range(70, 100))], features)


def _tie(engine, phrase, modifier, node=0):
    """Whether ``modifier`` selects ``node`` and leads ``phrase`` on it by a tie only."""
    named = engine.cosines(modifier)
    lead = modifier_lead(engine, node, engine.embedding(phrase), node, named, True)
    return engine.best_node(modifier, named) == node and 0 < lead <= PART_TIE * contrast(engine.cosines(phrase))


def test_on_a_tie_a_part_below_the_object_answers_and_the_object_otherwise(minilm):
    """"camera lens" scores the camera's node a hair below "camera" (a tie): the phrase may name
    the object or a part of it, and the node below that the phrase sets apart answers when there
    is one."""
    engine = _camera(minilm, 0.3)
    assert engine.query("camera lens", check_parts=False).nodes == [0]
    assert _tie(engine, "camera lens", "camera")
    answer = engine.query("camera lens")
    assert answer.nodes == [1] and answer.match and answer.part_score >= 0.2
    # nothing below leans to the lens: the tie goes to the phrase, the object answers
    engine = _camera(minilm, -0.3)
    unchanged = engine.query("camera lens")
    assert _tie(engine, "camera lens", "camera")
    assert unchanged.nodes == [0] and unchanged.match and not unchanged.part_missing


def test_on_a_tie_a_fragment_promoted_to_its_object_does_not_answer_for_it(minilm):
    """"rabbit figurine" ties the bunny's node (0) between the phrase and "rabbit"; a fragment of
    a few views (1, 5 % of it) scores the phrase a little higher and is promoted to the bunny. On
    a tie nothing says the phrase names a part, so the node the promotion started from is not
    tried as the part's own: the bunny answers, the fragment holding too little of it to be its
    part."""
    rabbit, figurine = minilm.encode(["rabbit", "rabbit figurine"])
    tied = 1.5 * rabbit + figurine
    fragment = tied / np.linalg.norm(tied) + 0.1 * figurine
    features = np.stack([row / np.linalg.norm(row) for row in (tied, fragment)])
    engine = scene_engine(minilm, [-1, 0], [list(range(100)), list(range(95, 100))], features)
    assert engine.query("rabbit figurine", ancestor_tolerance=0.0, check_parts=False).nodes == [1]
    assert engine.query("rabbit figurine", check_parts=False).nodes == [0] and _tie(engine, "rabbit figurine", "rabbit")
    answer = engine.query("rabbit figurine")
    assert answer.nodes == [0] and answer.match and not answer.part_missing
