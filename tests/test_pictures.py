"""Pictures for people: captions and mask sheets."""

import numpy as np

from pairgs_ros.pictures import CAPTION_HEIGHT, PALETTE, mask_sheet, with_caption


def test_a_caption_goes_under_the_image_and_stays_within_its_width():
    image = np.full((30, 60, 3), 0.5, np.float32)
    short = with_caption(image, "'red mug': score 0.31, 120 points")
    assert short.shape == (30 + CAPTION_HEIGHT, 60, 3) and short.dtype == np.uint8
    assert np.all(short[:30] == 128) and short[30:].max() > 150  # the image kept, the text drawn
    long = with_caption(image, "x" * 500)
    assert long[30:, -3:].max() < 60  # cut before the edge
    assert not np.array_equal(with_caption(image, "a"), with_caption(image, "b"))


def test_a_mask_sheet_colours_each_mask_over_the_image():
    segments = np.full((3, 8, 10), -1, np.int64)
    segments[0, :4] = 5
    segments[1, :, :5] = 7
    segments[2, 2:6, 2:6] = 7
    image = np.zeros((8, 10, 3), np.float32)
    sheet = mask_sheet(segments, image, names=("a", "b", "c"))
    rows = 8 + CAPTION_HEIGHT
    assert sheet.shape == (2 * rows, 20, 3)
    first = sheet[:8, :10]
    expected = np.round(0.6 * PALETTE[5] * 255)
    assert np.abs(first[:4] - expected).max() <= 1 and np.all(first[4:] == 0)
    second, third = sheet[:8, 10:], sheet[rows:rows + 8, :10]
    seven = np.round(0.6 * PALETTE[7] * 255)
    assert np.abs(second[:, :5] - seven).max() <= 1 and np.all(second[:, 5:] == 0)
    assert np.abs(third[2:6, 2:6] - seven).max() <= 1  # one id, one colour at every level
    assert np.all(sheet[rows:, 10:] == 0)  # three levels: the fourth place empty
