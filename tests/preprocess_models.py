"""Tiny randomly initialised SAM and OpenCLIP models and a scripted mask generator: what the
preprocessing tests run on (offline, a few seconds; the fixtures are in tests/preprocess/conftest.py)."""

from dataclasses import dataclass, field
from functools import partial

import numpy as np
import torch

TINY_SAM = "tiny"
TINY_SAM_FILE = "tiny_sam.pth"
TINY_CLIP = "pairgs-tiny-clip"
TINY_CLIP_CONFIG = {"embed_dim": 512,
                    "vision_cfg": {"image_size": 224, "layers": 1, "width": 32, "patch_size": 32, "head_width": 16},
                    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1}}


def build_tiny_sam(img_size: int = 64):
    """segment-anything's model classes at a 64 px input, 4 × 4 embedding and small widths."""
    from segment_anything.modeling import ImageEncoderViT, MaskDecoder, PromptEncoder, Sam, TwoWayTransformer

    dim, patch = 32, 16
    grid = img_size // patch
    return Sam(
        image_encoder=ImageEncoderViT(img_size=img_size, patch_size=patch, embed_dim=16, depth=1, num_heads=2,
                                      mlp_ratio=2.0, out_chans=dim, norm_layer=partial(torch.nn.LayerNorm, eps=1e-6),
                                      use_rel_pos=True, window_size=0),
        prompt_encoder=PromptEncoder(embed_dim=dim, image_embedding_size=(grid, grid),
                                     input_image_size=(img_size, img_size), mask_in_chans=4),
        mask_decoder=MaskDecoder(num_multimask_outputs=3, transformer_dim=dim, iou_head_depth=2,
                                 iou_head_hidden_dim=16,
                                 transformer=TwoWayTransformer(depth=1, embedding_dim=dim, mlp_dim=64, num_heads=2)),
        pixel_mean=[123.675, 116.28, 103.53], pixel_std=[58.395, 57.12, 57.375]).eval()


@dataclass
class ScriptedMasks:
    """A mask generator that returns given label maps' regions, the same at all four levels.

    ``labels[stem]`` is an (H, W) int map (−1 none) at the preprocessing resolution.
    """

    labels: dict
    description: dict = field(default_factory=lambda: {"model": "scripted"})

    def generate(self, image, stem):
        from pairgs_ros.preprocess.levels import MaskSet

        label_map = self.labels[stem]
        assert label_map.shape == image.shape[:2]
        present = [v for v in np.unique(label_map) if v >= 0]
        masks = MaskSet.from_masks(np.stack([label_map == v for v in present])) if present \
            else MaskSet.empty(label_map.shape)
        return (masks,) * 4
