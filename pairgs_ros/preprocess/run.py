"""``pairgs preprocess``: a scene's images to LangSplat ``language_features/``.

Per image (one at a time, each view written atomically): SAM masks at four levels
(:mod:`.masks`), LangSplat's second NMS, painting and global ids (:mod:`.levels`), one OpenCLIP
feature per mask (:mod:`.clip`). A rerun skips the views already written (so an interrupted
run resumes) unless ``overwrite``; ``meta.json`` records the encoder, the settings and which run
wrote each view (:mod:`.provenance`): a rerun redoes the views another run wrote (with
``overwrite``) or is refused, and never mixes two kinds of features.
"""

from __future__ import annotations

import contextlib
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..errors import PairGSError, PathLike
from ..io.cameras.reader import read_cameras
from ..io.discovery import discover
from ..io.features import LEVEL_NAMES, META_FILE, image_stem, read_meta, write_view
from ..io.scene import GaussianScene
from ..params import Interval, Options
from .clip import (
    DEFAULT_MODEL,
    DEFAULT_PRETRAINED,
    CropEncoder,
    check_clip_checkpoint,
    clip_description,
    encode_masks,
)
from .levels import MaskSet, second_nms, segment_maps
from .masks import MaskGenerator, SamSettings, check_sam_checkpoint, sam_description
from .provenance import MetaRecord, checkpoint_hashes, differing, run_id, view_runs
from .views import (
    UP_CHOICES,
    ImageFile,
    RenderPlan,
    check_images,
    list_images,
    load_image,
    match_images,
    plan_renders,
    scene_image_folder,
)

FEATURES_FOLDER = "language_features"
STAGES = ("load", "masks", "clip", "write")


@dataclass(frozen=True)
class PreprocessOptions:
    """What ``pairgs preprocess`` takes (its flags); see ``docs/preprocess.md``."""

    images: Optional[str] = None
    render_views: Optional[int] = None
    up: str = "auto"
    sam_checkpoint: Optional[str] = None
    sam_model: str = "vit_h"
    clip_checkpoint: Optional[str] = None
    clip_model: str = DEFAULT_MODEL
    clip_pretrained: str = DEFAULT_PRETRAINED
    sam: SamSettings = field(default_factory=SamSettings)
    max_side: int = 1080
    device: str = "auto"
    overwrite: bool = False

    def __post_init__(self):
        Interval("int", 16, 16384).check("--max-side", self.max_side)
        if self.render_views is not None:
            Interval("int", 1, 10000).check("--render-views", self.render_views)
            if self.images is not None:
                raise PairGSError("give --images DIR or --render-views N, not both")
        Options(UP_CHOICES).check("--up", self.up)


@dataclass
class PreprocessReport:
    """What a run did.

    Attributes
    ----------
    folder : str
        The ``language_features`` folder.
    images : int
        Images with a camera (the views to have).
    processed : list of str
        Stems processed by this run.
    skipped : int
        Views already there, not redone.
    rendered : int
        Views rendered from the Gaussians.
    reused : int
        Rendered views of an earlier run used again (the same splat file and cameras).
    seconds : dict of stage -> list of float
        Per processed image, the seconds of each of :data:`STAGES`.
    masks : list of (4,) int
        Per processed image, the masks kept at each level.
    """

    folder: str
    images: int
    processed: List[str] = field(default_factory=list)
    skipped: int = 0
    rendered: int = 0
    reused: int = 0
    seconds: Dict[str, List[float]] = field(default_factory=lambda: {stage: [] for stage in STAGES})
    masks: List[Tuple[int, ...]] = field(default_factory=list)

    def per_image(self) -> np.ndarray:
        """(processed,) total seconds of each processed image."""
        return np.sum([self.seconds[stage] for stage in STAGES], axis=0) if self.processed else np.zeros(0)


def format_report(report: PreprocessReport) -> str:
    """The summary printed at the end of ``pairgs preprocess``."""
    lines = []
    if report.rendered:
        lines.append(f"rendered {report.rendered} views from the Gaussians")
    if report.reused:
        lines.append(f"reused {report.reused} rendered views (the splat file and the cameras are unchanged)")
    lines.append(f"{report.images} images: {len(report.processed)} processed, {report.skipped} already done "
                 f"-> {report.folder}")
    if report.processed:
        total = report.per_image()
        stages = ", ".join(f"{stage} {np.mean(report.seconds[stage]):.2f}" for stage in STAGES)
        lines.append(f"seconds per image: mean {total.mean():.2f}, min {total.min():.2f}, max {total.max():.2f} "
                     f"({stages})")
        counts = np.mean(report.masks, axis=0)
        lines.append(f"masks per image ({'/'.join(LEVEL_NAMES)}): " + "/".join(f"{c:.1f}" for c in counts))
    return "\n".join(lines)


def _done_stems(folder: str) -> set:
    if not os.path.isdir(folder):
        return set()
    names = set(os.listdir(folder))
    return {name[:-6] for name in names if name.endswith("_s.npy") and f"{name[:-6]}_f.npy" in names}


def _find_images(files, options: PreprocessOptions
                 ) -> Tuple[List[ImageFile], Optional[RenderPlan], Optional[GaussianScene]]:
    """The images to process; for ``--render-views``, the plan that renders them (not run yet)
    and the Gaussians it renders."""
    if options.render_views is not None:
        if files.gaussians is None:
            raise PairGSError("scene has no splat file to render views from (point_cloud.ply)", files.root)
        from ..io.gaussians import read_gaussians

        gaussians = read_gaussians(files.gaussians, files.gaussians_format)
        plan = plan_renders(files, gaussians, options.render_views, options.max_side, options.up)
        return plan.images(), plan, gaussians
    folder = options.images if options.images is not None else scene_image_folder(files)
    images = list_images(folder)
    cameras = []
    if files.cameras is not None:
        cameras = read_cameras(files.cameras, files.cameras_format)
        images = match_images(images, cameras, folder)
    else:
        warnings.warn(f"{files.root}: scene has no cameras (cameras.json or sparse/0); all "
                      f"{len(images)} images are processed but a build needs their cameras", stacklevel=2)
    check_images(images, cameras)
    return images, None, None


def _check_existing(folder: str, done: set, runs: Dict[str, Optional[str]], meta: Dict, expected: Dict,
                    overwrite: bool, stems: set) -> None:
    """Refuse to add views to views another run made (unless ``overwrite``, which redoes them, or
    the latest run had these settings: it was redoing them); with ``overwrite`` remove views of
    images that are no longer there."""
    if overwrite:
        stale = sorted(done - stems)
        for stem in stale:
            for suffix in ("_s.npy", "_f.npy"):
                os.unlink(os.path.join(folder, stem + suffix))
            runs.pop(stem, None)
        if stale:
            warnings.warn(f"{folder}: removed {len(stale)} view(s) with no image in this run "
                          f"(e.g. {stale[0]!r})", stacklevel=3)
        return
    current = run_id(expected)
    other = sorted(stem for stem, run in runs.items() if run != current)
    # The latest run had these settings and stopped: it was replacing those views, so go on.
    if other and meta.get("provenance") != current:
        first = runs[other[0]]
        made = "not made by pairgs preprocess" if first is None else \
            f"made with other {' and '.join(differing(meta, first, expected))} settings"
        raise PairGSError(f"{len(other)} of {len(runs)} views here were {made} (e.g. {other[0]!r}); pass --overwrite "
                          "to replace them", os.path.join(folder, META_FILE))


def _expected(options: PreprocessOptions, masks: Optional[MaskGenerator], encoder: Optional[CropEncoder],
              checkpoints: Dict[str, dict], plan: Optional[RenderPlan]) -> Dict:
    """The settings a run records: the encoder, and how masks and features are made (with the
    checkpoints' content hashes: two files of one name must not pass for the same weights; and,
    for rendered views, the key of the splat file and the cameras they are rendered from)."""
    def weights(description: Dict, path: Optional[str]) -> Dict:
        return {**description, "sha256": checkpoints[os.path.abspath(path)]["sha256"]} if path else description

    return {"encoder": encoder.name if encoder is not None else f"openclip:{options.clip_model}/"
                                                               f"{options.clip_pretrained}",
            "preprocess": {
                "masks": masks.description if masks is not None else weights(sam_description(
                    options.sam_model, options.sam_checkpoint, options.sam), options.sam_checkpoint),
                "clip": encoder.description if encoder is not None else weights(clip_description(
                    options.clip_model, options.clip_pretrained, options.clip_checkpoint), options.clip_checkpoint),
                "max_side": options.max_side, **({"renders": plan.key} if plan is not None else {})}}


def preprocess(scene: PathLike, options: PreprocessOptions = PreprocessOptions(),
               masks: Optional[MaskGenerator] = None, encoder: Optional[CropEncoder] = None,
               progress: bool = True) -> PreprocessReport:
    """Write ``SCENE/language_features/`` from the scene's images (or views rendered from it).

    ``masks`` and ``encoder`` replace SAM and OpenCLIP (loaded from the options' checkpoints)
    when given.
    """
    from tqdm import tqdm

    from ..device import resolve_device

    files = discover(scene)
    device = resolve_device(options.device)
    if masks is None:
        check_sam_checkpoint(options.sam_model, options.sam_checkpoint)
    if encoder is None:
        check_clip_checkpoint(options.clip_model, options.clip_pretrained, options.clip_checkpoint)
    images, plan, gaussians = _find_images(files, options)
    folder = os.path.join(files.root, FEATURES_FOLDER)
    meta = read_meta(folder)
    checkpoints = checkpoint_hashes([options.sam_checkpoint if masks is None else None,
                                     options.clip_checkpoint if encoder is None else None], meta)
    expected = _expected(options, masks, encoder, checkpoints, plan)
    done = _done_stems(folder)
    runs = view_runs(meta, done)
    _check_existing(folder, done, runs, meta, expected, options.overwrite, {image.stem for image in images})
    current = run_id(expected)
    todo = images if options.overwrite else [image for image in images if runs.get(image.stem) != current]
    report = PreprocessReport(folder=folder, images=len(images), skipped=len(images) - len(todo))
    if not todo:
        return report

    with flush_denormal():
        if masks is None:
            from .masks import SamMaskGenerator, load_sam

            masks = SamMaskGenerator(load_sam(options.sam_model, options.sam_checkpoint, device), options.sam,
                                     description=expected["preprocess"]["masks"], progress=progress)
        if encoder is None:
            from .clip import OpenCLIPImageEncoder

            encoder = OpenCLIPImageEncoder(options.clip_model, options.clip_pretrained, options.clip_checkpoint,
                                           device)
        if plan is not None:  # after the checkpoints loaded: a wrong one costs no render and leaves nothing
            report.rendered = plan.render(gaussians, device, progress)
            report.reused = 0 if report.rendered else len(plan.cameras)
        record = MetaRecord(folder, expected, encoder.dim, runs, meta, checkpoints)
        record.write()
        for image_file in tqdm(todo, desc="preprocess", unit="image", disable=not progress):
            _process(image_file, options.max_side, masks, encoder, folder, report)
            record.finished(image_file.stem)
    _warn_maskless(report)
    return report


def _warn_maskless(report: PreprocessReport) -> None:
    """One warning for the views this run gave no mask at any level: they add nothing to a build."""
    empty = [stem for stem, counts in zip(report.processed, report.masks) if not any(counts)]
    if empty:
        what = f"every one of the {len(empty)} views" if len(empty) == len(report.processed) else \
            f"{len(empty)} of {len(report.processed)} views (e.g. {empty[0]!r})"
        warnings.warn(f"{report.folder}: SAM kept no mask in {what}; they add nothing to a build (lower "
                      "--pred-iou-thresh or --stability-thresh, or check the checkpoint)", stacklevel=3)


@contextlib.contextmanager
def flush_denormal():
    """Flush denormals to zero inside (random and tiny weights make many: CPU inference is then
    15–25× slower), and only inside: the mode is process-wide, and scipy's cKDTree crashes under
    it on many duplicate points (as a build's kNN can meet)."""
    import torch

    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def _process(image_file: ImageFile, max_side: int, masks: MaskGenerator, encoder: CropEncoder, folder: str,
             report: PreprocessReport) -> None:
    """One image to one written view, timed by stage into ``report``."""
    clock = time.perf_counter()
    image = load_image(image_file.path, max_side)
    report.seconds["load"].append(time.perf_counter() - clock)

    clock = time.perf_counter()
    levels = tuple(second_nms(level) for level in masks.generate(image, image_file.stem))
    segments, _ = segment_maps(levels)
    report.seconds["masks"].append(time.perf_counter() - clock)

    clock = time.perf_counter()
    features = encode_masks(image, MaskSet.concat(levels, image.shape[:2]), encoder)
    report.seconds["clip"].append(time.perf_counter() - clock)

    clock = time.perf_counter()
    write_view(folder, image_file.stem, segments, features.reshape(-1, encoder.dim))
    report.seconds["write"].append(time.perf_counter() - clock)
    report.processed.append(image_file.stem)
    report.masks.append(tuple(len(level) for level in levels))
