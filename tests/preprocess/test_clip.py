"""Mask crops (black outside the mask, box, centred square, bilinear resize, OpenAI mean/std) and
per-mask features."""

import numpy as np
import pytest
import torch

from pairgs_ros.preprocess.clip import OPENAI_MEAN, OPENAI_STD, encode_masks, mask_crops, square_crop
from pairgs_ros.preprocess.levels import MaskSet


def _image(h=30, w=40, seed=0):
    return np.random.default_rng(seed).integers(1, 256, (h, w, 3), dtype=np.uint8)


def test_square_crop_blacks_out_the_outside_and_centres_the_box():
    image = _image()
    mask = np.zeros((30, 40), bool)
    mask[10:12, 5:9] = True  # a 2 x 4 box ...
    mask[10, 5] = False  # ... with one pixel outside the mask
    masks = MaskSet.from_masks(mask[None])
    square = square_crop(image, masks.patches[0], masks.boxes[0])
    assert square.shape == (4, 4, 3)
    assert not square[0].any() and not square[3].any()  # (4 - 2) // 2 = 1 black row above, 1 below
    np.testing.assert_array_equal(square[1:3], np.where(mask[10:12, 5:9, None], image[10:12, 5:9], 0))
    tall = np.zeros((30, 40), bool)
    tall[0:5, 0:2] = True  # 5 x 2: columns padded, (5 - 2) // 2 = 1 on the left
    masks = MaskSet.from_masks(tall[None])
    square = square_crop(image, masks.patches[0], masks.boxes[0])
    assert square.shape == (5, 5, 3) and not square[:, 0].any() and not square[:, 3:].any()
    np.testing.assert_array_equal(square[:, 1:3], image[0:5, 0:2])


def test_mask_crops_are_resized_and_normalised_with_openai_statistics():
    image = np.zeros((30, 40, 3), np.uint8)
    image[5:15, 0:40] = (200, 100, 50)
    mask = np.zeros((30, 40), bool)
    mask[5:15, 0:40] = True  # 10 x 40: a black band of 15 px above and below in the 40 px square
    crops = mask_crops(image, MaskSet.from_masks(mask[None]), [0], size=224)
    assert crops.shape == (1, 3, 224, 224) and crops.dtype == torch.float32
    mean, std = np.array(OPENAI_MEAN)[:, None, None], np.array(OPENAI_STD)[:, None, None]
    rgb = crops[0].numpy() * std + mean  # back to [0, 1]
    np.testing.assert_allclose(rgb[:, 112, 112], np.array([200, 100, 50]) / 255, atol=1e-5)
    np.testing.assert_allclose(rgb[:, 10, 112], 0, atol=1e-5)  # padding is black, normalised
    band = rgb[0, :, 112] > 0.5
    assert abs(band.sum() - 224 * 10 / 40) <= 2 and band[112]
    assert mask_crops(image, MaskSet.from_masks(mask[None]), [], size=32).shape == (0, 3, 32, 32)


class MeanColourEncoder:
    """A stand-in CLIP: the mean colour of a crop's mask pixels, counting its calls."""

    name, dim, input_size, device, description = "test:colour", 3, 32, torch.device("cpu"), {}

    def __init__(self):
        self.encoded = 0

    def encode(self, crops):
        self.encoded += len(crops)
        rgb = crops * torch.tensor(OPENAI_STD).view(1, 3, 1, 1) + torch.tensor(OPENAI_MEAN).view(1, 3, 1, 1)
        lit = rgb.sum(1, keepdim=True) > 0.05
        mean = (rgb * lit).sum((2, 3)) / lit.sum((2, 3))
        return torch.nn.functional.normalize(mean, dim=1).numpy()


def test_encode_masks_in_order_encoding_identical_masks_once():
    image = np.zeros((20, 30, 3), np.uint8)
    image[:, :10] = (255, 0, 0)
    image[:, 10:20] = (0, 255, 0)
    image[:, 20:] = (0, 0, 255)
    regions = np.zeros((3, 20, 30), bool)
    for k in range(3):
        regions[k, 2:18, 10 * k + 1:10 * k + 9] = True
    # as a run concatenates its levels: default holds all three, s and m repeat two of them
    masks = MaskSet.concat([MaskSet.from_masks(regions), MaskSet.from_masks(regions[[2, 0]]),
                            MaskSet.from_masks(regions[[1]])], (20, 30))
    encoder = MeanColourEncoder()
    features = encode_masks(image, masks, encoder, batch_size=2)
    assert encoder.encoded == 3 and features.shape == (6, 3) and features.dtype == np.float32
    np.testing.assert_allclose(features, np.eye(3)[[0, 1, 2, 2, 0, 1]], atol=1e-5)
    assert encode_masks(image, MaskSet.empty((20, 30)), encoder).shape == (0, 3)


@pytest.mark.parametrize("size", [224, 64])
def test_crops_of_a_uniform_mask_are_uniform(size):
    image = np.full((50, 50, 3), 77, np.uint8)
    mask = np.zeros((50, 50), bool)
    mask[3:40, 7:44] = True  # a 37 px square: no padding
    rgb = mask_crops(image, MaskSet.from_masks(mask[None]), [0], size=size)[0].numpy()
    expected = (77 / 255 - np.array(OPENAI_MEAN)) / np.array(OPENAI_STD)
    np.testing.assert_allclose(rgb.reshape(3, -1), np.repeat(expected[:, None], size * size, 1), atol=1e-5)
