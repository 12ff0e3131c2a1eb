"""The four-level SAM generator against segment-anything's own automatic generator (which is
LangSplat's level default) on a tiny random SAM, crops included."""

import numpy as np
import pytest
import torch

from pairgs_ros.errors import PairGSError
from pairgs_ros.preprocess.masks import SamMaskGenerator, SamSettings, load_sam


@pytest.fixture(scope="module")
def sam(tiny_sam):
    return load_sam(tiny_sam[0], tiny_sam[1], torch.device("cpu"))


def _image(seed=0):
    rng = np.random.default_rng(seed)
    image = np.full((48, 64, 3), 40, np.uint8)
    for _ in range(5):
        x, y = rng.integers(0, 48), rng.integers(0, 36)
        image[y:y + 12, x:x + 16] = rng.integers(0, 255, 3)
    return image


@pytest.mark.parametrize("crop_layers", [0, 1])
def test_level_default_is_segment_anythings_generator(sam, crop_layers):
    from segment_anything import SamAutomaticMaskGenerator

    image = _image()
    ours = SamMaskGenerator(sam, SamSettings(points_per_side=6, crop_layers=crop_layers, pred_iou_thresh=0.85,
                                             stability_thresh=0.9, min_region_area=0))
    default = ours.generate(image, "x")[0]
    reference = SamAutomaticMaskGenerator(sam, points_per_side=6, crop_n_layers=crop_layers, pred_iou_thresh=0.85,
                                          stability_score_thresh=0.9, min_mask_region_area=0).generate(image)
    assert len(default) == len(reference) > 0
    for k, record in enumerate(reference):
        np.testing.assert_array_equal(default.full(k), record["segmentation"])
        assert default.predicted_iou[k] == pytest.approx(record["predicted_iou"], abs=1e-6)
        assert default.stability[k] == pytest.approx(record["stability_score"], abs=1e-6)
        x, y, w, h = record["crop_box"]
        assert default.crop_area[k] == w * h


def test_levels_keep_one_multimask_output_each(sam):
    levels = SamMaskGenerator(sam, SamSettings(points_per_side=4, crop_layers=1, pred_iou_thresh=0.5,
                                               stability_thresh=0.5)).generate(_image(1), "x")
    assert all(len(level) for level in levels)
    assert set(levels[0].output.tolist()) <= {0, 1, 2}
    for index, level in enumerate(levels[1:]):
        assert set(level.output.tolist()) == {index}
    crop_areas = set(np.concatenate([level.crop_area for level in levels]).tolist())
    assert crop_areas <= {float(a) for a in _crop_areas()}


def _crop_areas():
    from segment_anything.utils.amg import generate_crop_boxes

    boxes, _ = generate_crop_boxes((48, 64), 1, 512 / 1500)
    return [(x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in boxes]


def test_settings_are_checked():
    with pytest.raises(PairGSError, match="--points-per-side"):
        SamSettings(points_per_side=0)
    with pytest.raises(PairGSError, match="--pred-iou-thresh"):
        SamSettings(pred_iou_thresh=1.5)
