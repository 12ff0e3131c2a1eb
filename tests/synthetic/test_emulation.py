import numpy as np

from pairgs_ros.synthetic.emulation import emulate_sam, mask_tables
from pairgs_ros.synthetic.layout import Entity, Layout
from pairgs_ros.synthetic.options import SynthOptions

# A table, a mug with its handle, and a box touching the handle, in a 4 × 6 view.
LAYOUT = Layout(pieces=[], entities=[Entity(0, "table", ("table",)), Entity(1, "mug", ("mug",)),
                                     Entity(2, "mug handle", ("mug handle",), parent=1), Entity(3, "box", ("box",))],
                touching=[(2, 3)])
OBJECTS = np.tile(np.array([0, 0, 1, 1, 3, 3], np.int32), (4, 1))
ENTITIES = np.tile(np.array([0, 0, 1, 2, 3, 3], np.int32), (4, 1))
FLAWLESS = {"jitter_px": 0, "miss_rate": 0.0, "no_mask_rate": 0.0}


def test_flawless_levels_are_the_true_regions():
    split = SynthOptions(part_split_rate=1.0, merge_rate=0.0, **FLAWLESS)
    rng = np.random.default_rng(0)
    default, small, medium, large = emulate_sam(OBJECTS, ENTITIES, LAYOUT, split, rng, rng)
    np.testing.assert_array_equal(default, ENTITIES)  # the handle split off the mug
    np.testing.assert_array_equal(small, ENTITIES)
    np.testing.assert_array_equal(medium, OBJECTS)
    np.testing.assert_array_equal(large, np.where(OBJECTS == 3, 1, OBJECTS))  # the box merged into the mug
    merged = SynthOptions(part_split_rate=0.0, merge_rate=1.0, **FLAWLESS)
    default = emulate_sam(OBJECTS, ENTITIES, LAYOUT, merged, rng, rng)[0]
    np.testing.assert_array_equal(default, large)


def test_the_default_level_never_depends_on_what_the_other_levels_draw():
    options = SynthOptions(jitter_px=1, no_mask_rate=0.3)
    first, second = np.random.default_rng(0), np.random.default_rng(0)
    others_differ = False
    for view in range(3):  # one rng across views, as the generator draws them
        a = emulate_sam(OBJECTS, ENTITIES, LAYOUT, options, first, np.random.default_rng([1, view]))
        b = emulate_sam(OBJECTS, ENTITIES, LAYOUT, options, second, np.random.default_rng([2, view]))
        np.testing.assert_array_equal(a[0], b[0])
        others_differ |= any(not np.array_equal(x, y) for x, y in zip(a[1:], b[1:]))
    assert others_differ


def test_a_mask_feature_mixes_the_captions_it_covers_by_pixel_share():
    entities = np.array([[0, 0, 0, 1, 1], [1, 1, 1, 1, 1]], np.int32)
    left = np.array([[5, 5, 5, 5, 5], [7, 7, 7, 7, 7]], np.int32)  # mask 5: 60 % entity 0; mask 7: all entity 1
    levels = [left, left.copy(), np.full_like(left, -1), np.full_like(left, -1)]
    features = {0: np.array([[1.0, 0.0, 0.0]]), 1: np.array([[0.0, 1.0, 0.0]])}
    rng = np.random.default_rng(0)
    segments, rows = mask_tables(levels, entities, features, [rng] * 4, noise=0.0)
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
    features = {0: np.array([[1.0, 0.0]]), 1: np.array([[0.0, 1.0]])}
    _, rows = mask_tables(levels, entities, features, [np.random.default_rng(0)] * 4, noise=0.0)
    np.testing.assert_allclose(rows, [[0.0, 1.0]], atol=1e-6)
