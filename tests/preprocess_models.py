"""Tiny randomly initialised SAM and OpenCLIP models saved as local checkpoint files, and a
scripted mask generator: what the preprocessing tests run on (offline, a few seconds).

Import the fixtures into a test module (``from preprocess_models import tiny_sam, tiny_clip``).
"""

import json
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import pytest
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


@pytest.fixture(scope="session")
def tiny_sam(tmp_path_factory):
    """(model name, checkpoint path) of a tiny SAM registered as ``--sam-model tiny``.

    Its IoU head predicts ≈ 0.9 and its mask logits are large, so that masks pass LangSplat's
    default thresholds (random weights would predict IoUs near 0).
    """
    from pairgs_ros.preprocess.masks import register_sam_model

    torch.manual_seed(0)
    sam = build_tiny_sam()
    with torch.no_grad():
        head = sam.mask_decoder.iou_prediction_head.layers[-1]
        head.weight.mul_(0.01)
        head.bias.fill_(0.9)
        for mlp in sam.mask_decoder.output_hypernetworks_mlps:
            mlp.layers[-1].weight.mul_(5000.0)
    path = tmp_path_factory.mktemp("sam") / TINY_SAM_FILE
    torch.save(sam.state_dict(), path)
    register_sam_model(TINY_SAM, build_tiny_sam, TINY_SAM_FILE)
    return TINY_SAM, str(path)


@pytest.fixture(scope="session")
def tiny_clip(tmp_path_factory):
    """(model name, checkpoint path) of a one-layer OpenCLIP registered with open_clip."""
    import open_clip

    folder = tmp_path_factory.mktemp("clip")
    (folder / f"{TINY_CLIP}.json").write_text(json.dumps(TINY_CLIP_CONFIG))
    open_clip.add_model_config(folder / f"{TINY_CLIP}.json")
    torch.manual_seed(0)
    model = open_clip.create_model(TINY_CLIP)
    path = folder / "open_clip_pytorch_model.bin"
    torch.save(model.state_dict(), path)
    return TINY_CLIP, str(path)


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
