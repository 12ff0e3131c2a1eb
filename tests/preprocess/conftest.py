"""Fixtures: tiny random SAM and OpenCLIP checkpoints in temporary folders, built once per session."""

import json

import pytest
import torch
from preprocess_models import TINY_CLIP, TINY_CLIP_CONFIG, TINY_SAM, TINY_SAM_FILE, build_tiny_sam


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
