import numpy as np

from pairgs_ros.synthetic.sam_like import _imperfect, emulate_sam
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


def _only(**flaws):
    """Options with every SAM flaw off except ``flaws``."""
    return SynthOptions(**{**FLAWLESS, "small_px": 0, **flaws})


def test_thin_structures_lose_their_mask_and_the_body_keeps_it():
    labels = np.full((20, 24), -1, np.int32)
    labels[5:15, 2:12] = 1                  # a 10 × 10 body
    labels[9, 12:20] = 1                    # a handle one pixel wide
    kept = _imperfect(labels.copy(), _only(thin_miss_rate=1.0, thin_px=2), np.random.default_rng(0))
    assert (kept[9, 13:20] == -1).all()
    assert (kept[5:15, 2:12] == 1).sum() >= 88  # an opening only rounds the body's corners
    untouched = _imperfect(labels.copy(), _only(thin_miss_rate=0.0), np.random.default_rng(0))
    np.testing.assert_array_equal(untouched, labels)


def test_textured_masks_break_into_fragments_that_cover_them():
    labels = np.full((20, 30), 0, np.int32)
    labels[2:18, 2:14] = 1                  # textured
    labels[2:18, 16:28] = 2                 # plain
    for seed in range(5):
        cut = _imperfect(labels.copy(), _only(fragment_rate=1.0), np.random.default_rng(seed), textured={1})
        pieces = np.unique(cut[labels == 1])
        assert 2 <= len(pieces) <= 4 and not set(pieces) & {0, 2, -1}
        np.testing.assert_array_equal(cut[labels != 1], labels[labels != 1])


def test_a_leak_grows_a_mask_over_one_side_by_at_most_leak_px():
    from scipy import ndimage

    labels = np.zeros((30, 30), np.int32)   # the table
    labels[10:20, 10:20] = 1                # an object on it
    grown_any = False
    for seed in range(6):
        out = _imperfect(labels.copy(), _only(leak_rate=1.0, leak_px=4), np.random.default_rng(seed))
        for value in (0, 1):
            taken = (out == value) & (labels != value)
            near = ndimage.binary_dilation(labels == value, iterations=4)
            assert not (taken & ~near).any()
        taken = (out == 1) & (labels == 0)
        grown_any |= taken.any()
        ring = ndimage.binary_dilation(labels == 1, iterations=1) & (labels == 0)
        assert (taken & ring).sum() <= 0.75 * ring.sum()  # one side of the outline, not all of it
    assert grown_any
