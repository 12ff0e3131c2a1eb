import numpy as np

from pairgs_ros.synthetic.clip_like import CaptionSpace, caption_space, mask_feature, mask_tables
from pairgs_ros.synthetic.layout import Entity, Layout
from pairgs_ros.synthetic.options import SynthOptions

def test_a_mask_feature_mixes_the_captions_it_covers_by_pixel_share():
    entities = np.array([[0, 0, 0, 1, 1], [1, 1, 1, 1, 1]], np.int32)
    left = np.array([[5, 5, 5, 5, 5], [7, 7, 7, 7, 7]], np.int32)  # mask 5: 60 % entity 0; mask 7: all entity 1
    levels = [left, left.copy(), np.full_like(left, -1), np.full_like(left, -1)]
    space = CaptionSpace({0: np.array([[1.0, 0.0, 0.0]]), 1: np.array([[0.0, 1.0, 0.0]])}, {})
    rng = np.random.default_rng(0)
    segments, rows = mask_tables(levels, entities, space, [rng] * 4, SynthOptions(feature_noise=0.0))
    assert segments.shape == (4, 2, 5) and rows.shape == (4, 3)
    np.testing.assert_array_equal(segments[0], np.where(left == 5, 0, 1))
    np.testing.assert_array_equal(segments[1], np.where(left == 5, 2, 3))
    assert (segments[2:] == -1).all()
    mixed = np.array([0.6, 0.4, 0.0]) / np.linalg.norm([0.6, 0.4])
    np.testing.assert_allclose(rows[[0, 2]], [mixed, mixed], atol=1e-6)
    np.testing.assert_allclose(rows[[1, 3]], [[0, 1, 0], [0, 1, 0]], atol=1e-6)


def test_entities_under_a_tenth_of_a_mask_do_not_colour_its_feature():
    entities = np.array([[0] + [1] * 19], np.int32)  # entity 0 covers 5 % of the one mask
    levels = [np.zeros_like(entities)] + [np.full_like(entities, -1)] * 3
    space = CaptionSpace({0: np.array([[1.0, 0.0]]), 1: np.array([[0.0, 1.0]])}, {})
    _, rows = mask_tables(levels, entities, space, [np.random.default_rng(0)] * 4, SynthOptions(feature_noise=0.0))
    np.testing.assert_allclose(rows, [[0.0, 1.0]], atol=1e-6)


def test_the_larger_entity_of_a_crop_outweighs_its_pixel_share():
    space = CaptionSpace({0: np.array([[1.0, 0.0]]), 1: np.array([[0.0, 1.0]])}, {})
    truth, count = np.array([0, 1]), np.array([70, 30])
    plain = mask_feature(truth, count, space, SynthOptions(feature_noise=0.0), np.random.default_rng(0))
    salient = mask_feature(truth, count, space, SynthOptions(feature_noise=0.0, salience_power=2.0),
                           np.random.default_rng(0))
    np.testing.assert_allclose(plain, np.array([0.7, 0.3]) / np.linalg.norm([0.7, 0.3]), atol=1e-6)
    np.testing.assert_allclose(salient, np.array([0.49, 0.09]) / np.linalg.norm([0.49, 0.09]), atol=1e-6)


def test_a_part_mask_is_seen_partly_as_its_object():
    space = CaptionSpace({1: np.array([[1.0, 0.0]]), 2: np.array([[0.0, 1.0]])}, {2: 1})
    options = SynthOptions(feature_noise=0.0, part_confusion=0.4)
    part = mask_feature(np.array([2]), np.array([50]), space, options, np.random.default_rng(0))
    np.testing.assert_allclose(part, np.array([0.4, 0.6]) / np.linalg.norm([0.4, 0.6]), atol=1e-6)
    whole = mask_feature(np.array([1]), np.array([50]), space, options, np.random.default_rng(0))
    np.testing.assert_allclose(whole, [1.0, 0.0], atol=1e-6)  # an object's own mask is unchanged


class _Recorder:
    """An encoder that remembers what it was asked to embed (one-hot rows by text)."""

    def __init__(self):
        self.texts = []

    def encode(self, texts):
        self.texts += list(texts)
        rows = np.zeros((len(texts), 64), np.float32)
        rows[np.arange(len(texts)), [hash(t) % 64 for t in texts]] = 1.0
        return rows


def test_colour_confusion_mixes_each_caption_with_its_colourless_embedding():
    layout = Layout(pieces=[], entities=[Entity(0, "soccer ball", ("soccer ball", "a black and white football")),
                                         Entity(1, "lego brick", ("a small red toy brick",))], touching=[])
    encoder = _Recorder()
    space = caption_space(layout, encoder, SynthOptions(colour_confusion=0.5))
    assert {"a football", "a small toy brick", "soccer ball"} <= set(encoder.texts)
    assert space.captions[1].shape == (1, 64) and np.allclose(np.linalg.norm(space.captions[1], axis=1), 1)
    assert space.shared is None and space.gap is None
    encoder = _Recorder()
    caption_space(layout, encoder, SynthOptions())
    assert encoder.texts == ["soccer ball", "a black and white football", "a small red toy brick"]


def test_the_v2_features_have_clips_cosine_scale(minilm):
    """Text-image cosines of CLIP ViT-B/16: about 0.2-0.35 for the right object, a wrong one or
    a generic word well within 0.2 below it, two views of one object alike (docs/eval/emulation.md)."""
    from pairgs_ros.query import CANONICAL_NEGATIVES
    from pairgs_ros.synthetic.layout import build_layout

    layout = build_layout(np.random.default_rng(0))
    objects = [e for e in layout.entities if e.parent < 0 and e.name not in ("table", "jenga block")]
    names = minilm.encode([e.name for e in objects])
    generic = minilm.encode(list(CANONICAL_NEGATIVES))
    for preset, low, high in (("v2", 0.2, 0.4), ("v1", 0.3, 0.5)):
        options = SynthOptions.from_json(preset)
        space = caption_space(layout, minilm, options)
        rng = np.random.default_rng(0)
        views = np.array([[mask_feature(np.array([e.id]), np.array([100]), space, options, rng) for _ in range(8)]
                          for e in objects])                         # (objects, views, D)
        cosines = views @ names.T                                    # (objects, views, names)
        right = np.mean([cosines[i, :, i] for i in range(len(objects))])
        wrong = np.mean([cosines[i, :, j] for i in range(len(objects)) for j in range(len(objects)) if i != j])
        same = np.mean([views[i, 0] @ views[i, 1] for i in range(len(objects))])
        assert low <= right <= high, (preset, right)
        if preset == "v2":
            assert 0.05 <= right - wrong <= 0.2 and (views @ generic.T).mean() < right
            assert same > 0.8
        else:  # v1: caption embeddings under noise that only many views average out
            assert same < 0.4
