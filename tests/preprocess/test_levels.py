"""The four levels on hand-made masks: split, both NMS steps, small regions, second NMS, painting
and global ids (shared/PREPROCESS.md)."""

import numpy as np
import pytest
from scipy import ndimage

from pairgs_ros.preprocess.levels import (
    MaskSet,
    box_nms,
    clean_small_regions,
    filter_level,
    nms_across_crops,
    nms_within_crop,
    paint,
    remove_small_regions,
    second_nms,
    segment_maps,
    split_levels,
)

SHAPE = (40, 50)


def _rect(x0, y0, x1, y1, shape=SHAPE):
    """A full (H, W) mask of the inclusive rectangle."""
    mask = np.zeros(shape, bool)
    mask[y0:y1 + 1, x0:x1 + 1] = True
    return mask


def _set(masks, **fields):
    return MaskSet.from_masks(np.stack(masks), **{k: np.asarray(v) for k, v in fields.items()})


def _full(masks: MaskSet):
    return np.stack([masks.full(k) for k in range(len(masks))]) if len(masks) else np.zeros((0,) + masks.shape, bool)


def test_mask_set_stores_box_patches():
    mask = _rect(3, 4, 9, 6)
    mask[5, 5] = False
    masks = _set([mask, _rect(0, 0, 49, 39)])
    assert masks.boxes.tolist() == [[3, 4, 9, 6], [0, 0, 49, 39]]
    assert masks.patches[0].shape == (3, 7) and masks.areas().tolist() == [20, 2000]
    np.testing.assert_array_equal(masks.full(0), mask)
    assert masks.pixel_matrix().sum(axis=1).A1.tolist() == [20, 2000]


def test_split_levels_by_multimask_output():
    masks = _set([_rect(k, k, k + 5, k + 5) for k in range(6)], output=[0, 1, 2, 0, 1, 2])
    default, s, m, l = split_levels(masks)
    assert len(default) == 6
    assert [b[0] for b in s.boxes] == [0, 3] and [b[0] for b in m.boxes] == [1, 4] and [b[0] for b in l.boxes] == [2, 5]


def test_box_nms_keeps_in_score_order_and_equal_scores_in_index_order():
    boxes = np.array([[0, 0, 10, 10], [0, 0, 10, 9], [20, 20, 30, 30], [40, 0, 45, 5], [0, 0, 9, 10]])
    scores = np.array([0.5, 0.9, 0.5, 0.5, 0.2])
    # 1 beats 0 and 4 (IoU 0.9); 2 and 3 tie with 0 and stay in index order
    assert box_nms(boxes, scores, 0.7).tolist() == [1, 2, 3]
    assert box_nms(boxes, scores, 0.95).tolist() == [1, 0, 2, 3, 4]
    assert box_nms(np.zeros((0, 4)), np.zeros(0), 0.7).tolist() == []


def test_nms_within_crop_scores_by_predicted_iou():
    masks = _set([_rect(0, 0, 10, 10), _rect(0, 0, 10, 9), _rect(30, 20, 40, 30)], predicted_iou=[0.8, 0.95, 0.7])
    kept = nms_within_crop(masks)
    assert kept.boxes[:, 0].tolist() == [0, 30] and kept.predicted_iou.tolist() == pytest.approx([0.95, 0.7])


def test_nms_across_crops_prefers_smaller_crops():
    masks = _set([_rect(0, 0, 10, 10), _rect(0, 0, 10, 9), _rect(30, 20, 40, 30)], crop_area=[2000, 600, 2000],
                 predicted_iou=[0.99, 0.5, 0.9])
    kept = nms_across_crops(masks)
    assert kept.crop_area.tolist() == [600, 2000] and kept.boxes[:, 0].tolist() == [0, 30]


def _sam_cleanup(mask, min_area):
    """SAM's remove_small_regions (holes, then islands) on the full image, for reference."""
    eight = np.ones((3, 3), bool)
    changed = False
    labels, n = ndimage.label(~mask, structure=eight)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    small = [i + 1 for i, size in enumerate(sizes) if size < min_area]
    if small:
        mask, changed = mask | np.isin(labels, small), True
    labels, n = ndimage.label(mask, structure=eight)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    if any(sizes < min_area):
        large = [i + 1 for i, size in enumerate(sizes) if size >= min_area]
        mask, changed = np.isin(labels, large or [int(np.argmax(sizes)) + 1]), True
    return mask, changed


def test_small_regions_fill_holes_and_drop_islands():
    mask = _rect(5, 5, 30, 30)
    mask[10:12, 10:12] = False  # a 4 px hole: filled
    mask[15:27, 15:27] = False  # a 144 px hole: kept
    mask[35:37, 40:42] = True  # a 4 px island: dropped
    masks = _set([mask])
    out, box, changed = remove_small_regions(masks.patches[0], masks.boxes[0], SHAPE, 100)
    expected = _rect(5, 5, 30, 30)
    expected[15:27, 15:27] = False
    assert changed and box.tolist() == [5, 5, 30, 30]
    np.testing.assert_array_equal(MaskSet(SHAPE, box[None], (out,), [1], [1], [1], [-1]).full(0), expected)
    same, _, changed = remove_small_regions(out, box, SHAPE, 100)
    assert not changed and np.array_equal(same, out)
    # every island small: the largest stays
    tiny = _set([_rect(0, 0, 2, 2) | _rect(10, 10, 11, 11)])
    out, box, changed = remove_small_regions(tiny.patches[0], tiny.boxes[0], SHAPE, 100)
    assert changed and box.tolist() == [0, 0, 2, 2] and out.all()


@pytest.mark.parametrize("seed", range(12))
def test_small_regions_match_a_full_image_reference(seed):
    """Background reaching past the box counts its full size in the image (strips, corners, edges)."""
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(8, 30)), int(rng.integers(8, 30)))
    mask = ndimage.binary_opening(rng.random(shape) < rng.uniform(0.3, 0.8)) if seed % 3 else rng.random(shape) < 0.6
    if seed % 4 == 0:  # a band across the whole width with a thin strip below it
        mask[:] = False
        mask[2:shape[0] - 2] = rng.random((shape[0] - 4, shape[1])) < 0.9
    if not mask.any():
        mask[0, 0] = True
    masks = MaskSet.from_masks(mask[None])
    for min_area in (3, 10, 40):
        expected, expected_changed = _sam_cleanup(mask, min_area)
        out, box, changed = remove_small_regions(masks.patches[0], masks.boxes[0], shape, min_area)
        got = MaskSet(shape, box[None], (out,), [1], [1], [1], [-1]).full(0)
        np.testing.assert_array_equal(got, expected, err_msg=f"min_area {min_area}")
        assert changed == expected_changed


def test_cleanup_prefers_unchanged_masks_in_its_nms():
    holed = _rect(0, 0, 20, 20)
    holed[5, 5] = False  # changed by the cleanup
    clean = _rect(0, 0, 20, 19)  # nearly the same box, unchanged
    other = _rect(30, 0, 45, 15)
    kept = clean_small_regions(_set([holed, other, clean]), min_area=10)
    np.testing.assert_array_equal(_full(kept), np.stack([other, clean]))  # unchanged first, in their order
    # a changed mask that survives comes back cleaned, after the unchanged ones
    kept = clean_small_regions(_set([holed, other]), min_area=10)
    np.testing.assert_array_equal(_full(kept), np.stack([other, _rect(0, 0, 20, 20)]))


def test_filter_level_merges_crops():
    crop_a = _set([_rect(0, 0, 10, 10)], crop_area=[500])
    crop_b = _set([_rect(0, 0, 10, 10), _rect(20, 20, 30, 30)], crop_area=[2000, 2000])
    out = filter_level([crop_b, crop_a], SHAPE)
    assert out.crop_area.tolist() == [500, 2000]  # the duplicate from the larger crop is gone
    single = filter_level([crop_b], SHAPE)  # one crop: no NMS across crops
    assert len(single) == 2


def test_second_nms_drops_overlaps_low_scores_and_nested_masks():
    big = _rect(0, 0, 29, 29)  # 900 px
    near_copy = _rect(0, 0, 29, 28)  # IoU 0.967 with big
    inner = _rect(2, 2, 11, 11)  # 100 px, all inside big, covering 11 % of it: nested
    apart = _rect(35, 0, 49, 14)
    weak = _rect(35, 20, 49, 39)
    masks = _set([near_copy, inner, big, apart, weak], stability=[0.9, 0.95, 0.95, 0.9, 0.7],
                 predicted_iou=[0.95, 0.95, 0.95, 0.9, 0.9])
    kept = second_nms(masks)
    # near_copy (0.855) loses to big (0.9025); inner is nested; weak scores 0.63 <= 0.7.
    # The survivors keep the generator's order: big before apart.
    np.testing.assert_array_equal(_full(kept), np.stack([big, apart]))


def test_second_nms_drops_on_iou_with_a_dropped_higher_mask():
    a = _rect(0, 0, 19, 19)
    b = _rect(0, 0, 19, 18)  # IoU(a, b) = 0.95
    c = _rect(0, 0, 19, 17)  # IoU(b, c) = 0.947, IoU(a, c) = 0.9
    kept = second_nms(_set([c, b, a], stability=[0.8, 0.9, 1.0], predicted_iou=[1, 1, 1]))
    np.testing.assert_array_equal(_full(kept), a[None])


def test_second_nms_keeps_the_top_three_when_no_score_passes():
    masks = _set([_rect(10 * k, 0, 10 * k + 8, 8) for k in range(5)], stability=[0.5, 0.6, 0.1, 0.65, 0.2],
                 predicted_iou=np.ones(5))
    kept = second_nms(masks)
    assert kept.boxes[:, 0].tolist() == [0, 10, 30]  # the best three, in the generator's order
    assert len(second_nms(MaskSet.empty(SHAPE))) == 0


def test_nesting_needs_both_shares():
    outer = _rect(0, 0, 9, 9)  # 100 px
    half_in = _rect(5, 0, 14, 9)  # 100 px, half inside outer: not nested
    mostly_in = _rect(0, 0, 9, 10)  # 110 px, 91 % inside outer but covering all of it: not nested
    for other in (half_in, mostly_in):
        kept = second_nms(_set([outer, other], stability=[0.9, 0.9], predicted_iou=[0.99, 1.0]), iou_threshold=1.0)
        assert len(kept) == 2


def test_painting_order_later_masks_win():
    first, second = _rect(0, 0, 9, 9), _rect(5, 5, 14, 14)
    painted = paint(_set([first, second]))
    assert painted[0, 0] == 0 and painted[7, 7] == 1 and painted[14, 14] == 1 and painted[20, 20] == -1
    painted = paint(_set([second, first]))
    assert painted[7, 7] == 1 and painted[14, 14] == 0


def test_global_ids_run_on_across_levels_and_empty_levels_are_minus_one():
    def level(n):
        return _set([_rect(6 * k, 0, 6 * k + 4, 4) for k in range(n)]) if n else MaskSet.empty(SHAPE)

    segments, offsets = segment_maps((level(2), level(0), level(3), level(1)))
    assert segments.shape == (4,) + SHAPE and segments.dtype == np.int32
    assert offsets.tolist() == [0, 2, 2, 5]
    assert np.unique(segments[0]).tolist() == [-1, 0, 1]
    assert np.all(segments[1] == -1)
    assert np.unique(segments[2]).tolist() == [-1, 2, 3, 4]
    assert np.unique(segments[3]).tolist() == [-1, 5]
    assert segments[2, 0, 12] == 4 and segments[0, 0, 6] == 1
