"""Seconds per image of ``pairgs preprocess`` with full-size, randomly initialised SAM ViT-B and
OpenCLIP ViT-B-16 (the compute of the real weights; their masks are random):

    python -m pairgs_ros.bench.preprocess_speed --out bench_out [--runs fast,fast-all,default]

Each run preprocesses the same 1440 × 1080 view, rendered from ``--ply`` (default: the shared
donut), through the user's path (checkpoint files, the driver). Runs: ``fast`` (16 × 16 points,
no crops) and ``default`` (LangSplat's 32 × 32 points and 2 × 2 crops) with LangSplat's
thresholds; ``-all`` variants set both thresholds to 0 so that every prediction is upscaled and
filtered, the most decode work a real model could cause (random weights predict low IoUs, so
with the thresholds most predictions stop before upscaling: a lower bound). Random masks are
few, so the CLIP cost per mask crop is timed apart. Wall seconds depend on what else runs on
the machine: the process CPU seconds and the load average are recorded with them. Writes
``preprocess_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from typing import Dict

RUNS = {
    "fast": dict(points_per_side=16, crop_layers=0),
    "fast-all": dict(points_per_side=16, crop_layers=0, pred_iou_thresh=0.0, stability_thresh=0.0),
    "default": dict(points_per_side=32, crop_layers=1),
    "default-all": dict(points_per_side=32, crop_layers=1, pred_iou_thresh=0.0, stability_thresh=0.0),
}


def _timed_encodings(generator) -> Dict[str, float]:
    """Count the generator's SAM image encodings and their seconds (wraps its predictor)."""
    predictor, clock = generator._predictor, {"encodings": 0, "encode_s": 0.0}
    set_image = predictor.set_image

    def timed(image, *args, **kwargs):
        started = time.perf_counter()
        set_image(image, *args, **kwargs)
        clock["encodings"] += 1
        clock["encode_s"] += time.perf_counter() - started

    predictor.set_image = timed
    return clock


def run(name: str, scene: str, images: str, checkpoints: Dict[str, str]) -> Dict:
    import torch

    from ..preprocess.clip import OpenCLIPImageEncoder
    from ..preprocess.masks import SamMaskGenerator, SamSettings, load_sam, sam_description
    from ..preprocess.run import PreprocessOptions, preprocess

    settings = SamSettings(**RUNS[name])
    device = torch.device("cpu")
    generator = SamMaskGenerator(load_sam("vit_b", checkpoints["sam"], device), settings,
                                 description=sam_description("vit_b", checkpoints["sam"], settings), progress=True)
    encoder = OpenCLIPImageEncoder("ViT-B-16", "random", checkpoints["clip"], device)
    clock = _timed_encodings(generator)
    crops = {"count": 0}
    encode = encoder.encode

    def counted(batch):
        crops["count"] += len(batch)
        return encode(batch)

    encoder.encode = counted
    options = PreprocessOptions(images=images, sam=settings, sam_model="vit_b", device="cpu", overwrite=True)
    cpu = time.process_time()
    report = preprocess(scene, options, masks=generator, encoder=encoder, progress=True)
    cpu = time.process_time() - cpu
    seconds = {stage: float(values[0]) for stage, values in report.seconds.items()}
    return {"run": name, "settings": RUNS[name], "seconds": float(report.per_image()[0]), "stages": seconds,
            "cpu_seconds": cpu, "load_average": os.getloadavg(),
            "sam_encodings": clock["encodings"], "sam_encode_s": clock["encode_s"],
            "masks_per_level": list(report.masks[0]), "clip_crops": crops["count"]}


def clip_seconds_per_crop(checkpoint: str, crops: int) -> float:
    """Seconds per mask crop of the OpenCLIP ViT-B-16 image tower, in batches of 32."""
    import torch

    from ..preprocess.clip import OpenCLIPImageEncoder
    from ..preprocess.run import flush_denormal

    encoder = OpenCLIPImageEncoder("ViT-B-16", "random", checkpoint, torch.device("cpu"))
    batch = torch.randn(min(crops, 32), 3, encoder.input_size, encoder.input_size)
    with flush_denormal():
        encoder.encode(batch[:1])  # warm-up
        started, done = time.perf_counter(), 0
        while done < crops:
            done += len(encoder.encode(batch[:crops - done]))
    return (time.perf_counter() - started) / crops


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--runs", default="fast,fast-all,default",
                        help=f"comma-separated of {', '.join(RUNS)} (empty: only the CLIP crop timing)")
    parser.add_argument("--clip-crops", type=int, default=64, help="crops for the CLIP seconds-per-crop timing")
    parser.add_argument("--ply", default=os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data",
                                                      "real", "donut_fused.ply"))
    args = parser.parse_args(argv)
    import open_clip
    import torch
    from segment_anything import sam_model_registry

    from ..io.discovery import discover
    from ..io.gaussians import read_gaussians
    from ..preprocess.views import render_views
    from .runner import machine

    os.makedirs(args.out, exist_ok=True)
    results = {"machine": machine(), "torch_threads": torch.get_num_threads(), "runs": []}
    with tempfile.TemporaryDirectory() as folder:
        torch.manual_seed(0)
        checkpoints = {"sam": os.path.join(folder, "sam_vit_b_random.pth"),
                       "clip": os.path.join(folder, "open_clip_vit_b_16_random.bin")}
        torch.save(sam_model_registry["vit_b"]().state_dict(), checkpoints["sam"])
        torch.save(open_clip.create_model("ViT-B-16").state_dict(), checkpoints["clip"])
        scene = os.path.join(folder, "scene")
        os.makedirs(scene)
        shutil.copy(args.ply, os.path.join(scene, "point_cloud.ply"))
        files = discover(scene)
        renders, _ = render_views(files, read_gaussians(files.gaussians), 1, 1080, device="cpu", progress=False)
        for name in filter(None, (n.strip() for n in args.runs.split(","))):
            result = run(name, scene, renders, checkpoints)
            results["runs"].append(result)
            print(json.dumps(result), flush=True)
        results["clip_seconds_per_crop"] = clip_seconds_per_crop(checkpoints["clip"], args.clip_crops)
        results["clip_load_average"] = os.getloadavg()
    with open(os.path.join(args.out, "preprocess_speed.json"), "w", encoding="utf-8") as handle:
        json.dump(results, handle, indent=1)
    print(f"{'run':<12} {'s/image':>8} {'CPU s':>7} {'SAM enc':>8} {'masks s':>8} {'clip s':>7} {'crops':>6}  "
          f"masks d/s/m/l  load")
    for r in results["runs"]:
        print(f"{r['run']:<12} {r['seconds']:8.1f} {r['cpu_seconds']:7.1f} {r['sam_encode_s']:8.1f} "
              f"{r['stages']['masks']:8.1f} {r['stages']['clip']:7.1f} {r['clip_crops']:6d}  "
              f"{'/'.join(map(str, r['masks_per_level'])):<14} {r['load_average'][0]:.1f}")
    print(f"OpenCLIP ViT-B-16: {results['clip_seconds_per_crop']:.3f} s per mask crop "
          f"(load {results['clip_load_average'][0]:.1f})")
    print(results["machine"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
