"""``pairgs``: the command-line entry point.

Every sub-command reports bad input as one line ``error: <file>: <what is wrong>`` on stderr
and exits with status 2 (usage errors too); warnings are one line each, ``warning: ...``;
Ctrl-C ends a command with ``error: interrupted`` and status 130. See ``docs/bad-input.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from typing import List, Optional

from .cli_models import add_commands, add_model_options, given_params, number
from .errors import PairGSError


def _cmd_inspect(args: argparse.Namespace) -> int:
    from .io.summary import format_summary, summarize_path

    try:
        summary = summarize_path(args.path, stats=args.stats)
    except PairGSError as exc:
        if args.json:  # a JSON reader of stdout gets an answer too
            print(json.dumps({"error": str(exc)}))
        raise
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0


def _cmd_masks(args: argparse.Namespace) -> int:
    import numpy as np

    from .io.discovery import discover
    from .io.features import LEVEL_NAMES, image_stem, read_language_features
    from .pictures import mask_sheet
    from .raster import save_png

    files = discover(args.scene)
    if files.features is None:
        raise PairGSError("scene has no language_features/ folder: make it with 'pairgs preprocess'", files.root)
    views = read_language_features(files.features).views
    stem = image_stem(args.view) if args.view else views[0].stem
    view = next((view for view in views if view.stem == stem), None)
    if view is None:
        raise PairGSError(f"no view {stem!r} (the {len(views)} views are {views[0].stem!r} ... {views[-1].stem!r})",
                          files.features)
    segments = np.asarray(view.segments)
    save_png(args.png, mask_sheet(segments, _view_picture(files, stem, view.shape)))
    counts = "/".join(str(len(np.unique(level[level >= 0]))) for level in segments)
    print(f"wrote {args.png}: view {stem!r}, masks per level ({'/'.join(LEVEL_NAMES)}): {counts}")
    return 0


def _view_picture(files, stem: str, shape):
    """The image a view's masks were made from (the scene's photo or render of that stem), at the
    masks' (H, W); None when there is none."""
    import os

    import numpy as np
    from PIL import Image

    from .preprocess.views import IMAGE_EXTENSIONS, RENDER_FOLDER, load_image, scene_image_folder

    try:
        folders = [scene_image_folder(files)]
    except PairGSError:  # no photos: renders, if any
        folders = []
    for folder in folders + [os.path.join(files.root, RENDER_FOLDER)]:
        for extension in IMAGE_EXTENSIONS + tuple(e.upper() for e in IMAGE_EXTENSIONS):
            path = os.path.join(folder, stem + extension)
            if os.path.isfile(path):
                image = Image.fromarray(load_image(path, max_side=16384)).resize(shape[::-1], Image.BILINEAR)
                return np.asarray(image, np.float32) / 255.0
    return None


def _cmd_convert(args: argparse.Namespace) -> int:
    from .io.formats.registry import splat_format
    from .io.gaussians import detect_format, read_gaussians
    from .io.scene import write_ply

    if not args.out.endswith(".ply"):
        raise PairGSError("the output is an INRIA PLY: give a .ply file name", args.out)
    kind = detect_format(args.input)
    scene = read_gaussians(args.input, kind, spz_axes=args.spz_axes)
    write_ply(scene, args.out)
    print(f"wrote {args.out}: {len(scene)} Gaussians, SH degree {scene.sh_degree}, from {splat_format(kind).label}")
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from .synthetic.options import SynthOptions
    from .synthetic.tabletop import generate

    given = {"n_gaussians": args.size, "train_views": args.views, "eval_views": args.eval_views,
             "width": args.width, "height": args.height,
             "objects": tuple(name.strip() for name in args.objects.split(",")) if args.objects else None}
    overrides = {name: value for name, value in given.items() if value is not None}
    options = SynthOptions.from_json(args.options, **overrides)
    summary = generate(args.out, seed=args.seed, options=options, force=args.force)
    print(json.dumps(summary))
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from .eval.evaluate import METHODS, evaluate
    from .eval.suites import SUITES, default_suite_folder, suite_scenes
    from .encoders import make_encoder

    methods = [m.strip() for m in args.methods.split(",")] if args.methods else list(METHODS)
    encoder = make_encoder("minilm")
    scenes = list(args.scenes)
    if args.suite:
        scenes += suite_scenes(args.suite, args.scene_dir or default_suite_folder(), encoder)
    if not scenes:
        raise PairGSError(f"give scene folders or --suite {'|'.join(SUITES)}")
    report = evaluate(scenes, args.out, methods=methods, encoder=encoder)
    print(f"{'method':<22} {'mIoU':>6} {'95% CI':>13} {'mAcc@.5':>8} {'3D IoU':>7} {'absent':>7} {'false':>6} "
          f"{'seconds':>8}")
    for name, m in report["methods"].items():
        low, high = m["miou_ci95"]
        absent = "-" if m["absent_rejection"] is None else f"{m['absent_rejection']:.2f}"
        print(f"{name:<22} {m['miou']:6.3f} {f'[{low:.3f},{high:.3f}]':>13} {m['macc50']:8.3f} {m['iou3d']:7.3f} "
              f"{absent:>7} {m['present_false_rejection']:6.2f} {m['seconds']:8.1f}")
    print(f"wrote {args.out}/results.json, report.md, miou.png, gallery.png")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    return run_demo(args.out)


def _cmd_lifecycle(args: argparse.Namespace) -> int:
    from .ros.lifecycle import lifecycle_command

    return lifecycle_command(args.action, node=args.node, timeout=args.timeout)


def _cmd_ask(args: argparse.Namespace) -> int:
    from .ros.ask import ask_command  # rclpy only here: the other commands run without ROS

    return ask_command(args.text, node=args.node, out=args.out, timeout=args.timeout, as_json=args.json)


def _cmd_preprocess(args: argparse.Namespace) -> int:
    from .preprocess.masks import SamSettings
    from .preprocess.run import PreprocessOptions, format_report, preprocess

    settings = SamSettings(points_per_side=args.points_per_side, crop_layers=args.crop_layers,
                           pred_iou_thresh=args.pred_iou_thresh, stability_thresh=args.stability_thresh)
    options = PreprocessOptions(images=args.images, render_views=args.render_views, up=args.up,
                                sam_checkpoint=args.sam_checkpoint, sam_model=args.sam_model,
                                clip_checkpoint=args.clip_checkpoint, clip_model=args.clip_model,
                                clip_pretrained=args.clip_pretrained, sam=settings, max_side=args.max_side,
                                device=args.device, overwrite=args.overwrite)
    print(format_report(preprocess(args.scene, options)))
    return 0


class _StageBar:
    """On a terminal: a bar over the build's stages, saying which runs now (stages IN and SR
    draw a bar of their own below it, over views and levels)."""

    NAMES = {"cache": "looking up the cached model", "load": "reading the inputs"}

    def __init__(self):
        from tqdm import tqdm

        from .params import STAGES

        self.stages = STAGES
        self.bar = tqdm(total=len(STAGES), desc="build", unit="stage", file=sys.stderr,
                        bar_format="{desc}: {n_fmt}/{total_fmt} stages |{bar:20}| {elapsed}")

    def __call__(self, stage: str) -> None:
        self.bar.n = self.stages.index(stage) if stage in self.stages else 0
        self.bar.set_description_str(f"build: {self.NAMES.get(stage, 'stage ' + stage)}")

    def close(self, done: bool) -> None:
        if done:
            self.bar.n = self.bar.total
            self.bar.set_description_str("build: done")
        self.bar.close()


def _cmd_build(args: argparse.Namespace) -> int:
    from .params import PairGSParams
    from .pipeline import build, format_timings

    terminal = sys.stderr.isatty()
    bar = _StageBar() if terminal else None
    try:
        model = build(args.scene, PairGSParams.from_dict(given_params(args)), device=args.device,
                      cache_dir=args.cache_dir, use_cache=not args.no_cache, progress=terminal, on_stage=bar)
    except BaseException:
        if bar is not None:
            bar.close(done=False)
        raise
    if bar is not None:
        bar.close(done=True)
    info = model.info
    print(format_timings(model))
    print(f"{info['gaussians']} Gaussians, {info['views']} views, {info['edges']} edges, "
          f"{len(model.tree)} tree nodes on {info['device']}; cache: {info.get('cache', 'off')}")
    return 0


def _cmd_register(args: argparse.Namespace) -> int:
    from .register import read_pairs, register

    pairs = read_pairs(args.pairs)
    try:
        registration = register(pairs[:, :3], pairs[:, 3:])
    except PairGSError as exc:
        raise exc.with_path(args.pairs) from None
    if args.json:
        print(json.dumps(registration.to_dict()))
        return 0
    report = registration.to_dict()
    print(f"scale {registration.scale:.6g}; residuals over {len(pairs)} pairs: rms {report['rms']:.4g}, "
          f"max {report['max']:.4g} (pair {int(registration.residuals.argmax()) + 1})")
    print(f"node:  pairgs_node --ros-args {registration.node_parameters(args.child_frame)} ...")
    print(f"tf2:   {registration.static_transform_command(args.frame, args.child_frame)}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line, like every other error of the command."""

    def error(self, message: str):
        raise PairGSError(f"{self.prog}: {message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    from .eval.suites import SUITES
    from .io.formats.registry import describe_inputs
    from .params import DEVICES, Interval
    from .preprocess.views import UP_CHOICES
    from .ros import TRANSITIONS

    parser = _Parser(
        prog="pairgs", description="PairGS: open-vocabulary segmentation of 3D Gaussian Splatting scenes.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    inspect = sub.add_parser("inspect", help="summarise a splat file, cameras.json, COLMAP model or scene folder",
                             description="Print counts, SH degree, bounding box, opacity/scale statistics, "
                                         "cameras, feature levels and masks per view; with --stats, the shape "
                                         "statistics of the Gaussians.")
    inspect.add_argument("path", help=f"{describe_inputs()}; a cameras.json or transforms.json, a COLMAP "
                                      "cameras.bin/.txt or model folder, or a scene folder")
    inspect.add_argument("--json", action="store_true", help="print one JSON object")
    inspect.add_argument("--stats", action="store_true",
                         help="also the shape statistics of the Gaussians (sizes, anisotropy, opacity, density; "
                              "with cameras: the up axis and how many Gaussians no camera sees), see docs/formats.md")
    inspect.set_defaults(run=_cmd_inspect)
    convert = sub.add_parser("convert", help="write any readable splat file as an INRIA 3DGS PLY",
                             description=f"Read {describe_inputs()} and write it as an INRIA PLY (SH degree "
                                         "kept).")
    convert.add_argument("input", help=f"the splat: {describe_inputs()}")
    convert.add_argument("out", help="the PLY to write (atomically)")
    convert.add_argument("--spz-axes", metavar="AXES",
                         help="axes a .spz was written in: RUB (the format's default) or RDF (the "
                              "PLY's, as splat-transform 3 and ply_to_spz write)")
    convert.set_defaults(run=_cmd_convert)

    masks = sub.add_parser("masks", help="draw a view's SAM masks at the four levels (from language_features/)",
                           description="Write a PNG of one view's mask maps, default/s/m/l two by two, each mask "
                                       "in a colour of its own over the view's image, with the mask counts.")
    masks.add_argument("scene", help="scene folder with language_features/")
    masks.add_argument("--view", help="the view (image name or stem; default: the first)")
    masks.add_argument("--png", required=True, help="the PNG to write")
    masks.set_defaults(run=_cmd_masks)

    pre = sub.add_parser("preprocess", help="SAM masks and CLIP features of a scene's images (language_features/)",
                         description="LangSplat's preprocessing: SAM masks at four levels (default/s/m/l) and "
                                     "one OpenCLIP feature per mask, written to SCENE/language_features/. "
                                     "Weights are local files; nothing is downloaded. See docs/preprocess.md.")
    pre.add_argument("scene", help="scene folder (its images/, cfg_args' source, or --images DIR)")
    pre.add_argument("--images", help="folder of the images (default: SCENE/images or cfg_args' source)")
    pre.add_argument("--render-views", type=int, metavar="N",
                     help="render N views from the Gaussians (the scene's cameras, else a hemisphere) "
                          "into SCENE/renders/ and use those: for a splat file alone (a rerun reuses them while "
                          "the splat file and the cameras are unchanged)")
    pre.add_argument("--up", choices=UP_CHOICES, default="auto",
                     help="--render-views without cameras: the scene's up axis for the hemisphere of views "
                          "(default auto: guessed from the ground plane, with a warning)")
    pre.add_argument("--sam-checkpoint", help="SAM weights, e.g. sam_vit_h_4b8939.pth")
    pre.add_argument("--sam-model", default="vit_h", help="vit_h (default), vit_l or vit_b, matching the checkpoint")
    pre.add_argument("--clip-checkpoint", help="OpenCLIP weights, e.g. open_clip_pytorch_model.bin of "
                                               "laion/CLIP-ViT-B-16-laion2B-s34B-b88K")
    pre.add_argument("--clip-model", default="ViT-B-16", help="OpenCLIP architecture (default ViT-B-16)")
    pre.add_argument("--clip-pretrained", default="laion2b_s34b_b88k",
                     help="tag of the weights in --clip-checkpoint, recorded for queries (default laion2b_s34b_b88k)")
    pre.add_argument("--points-per-side", type=int, default=32, help="SAM prompt grid per side (default 32)")
    pre.add_argument("--crop-layers", type=int, default=1, help="0: whole image only; 1: also 2x2 crops (default)")
    pre.add_argument("--pred-iou-thresh", type=float, default=0.7, help="keep masks with predicted IoU above this")
    pre.add_argument("--stability-thresh", type=float, default=0.85, help="keep masks at least this stable")
    pre.add_argument("--max-side", type=int, default=1080,
                     help="images taller than this are scaled to this height (LangSplat: 1080)")
    pre.add_argument("--device", default="auto", choices=DEVICES)
    pre.add_argument("--overwrite", action="store_true", help="redo every image (default: skip views already done)")
    pre.set_defaults(run=_cmd_preprocess)

    build = sub.add_parser("build", help="build (or load from cache) the PairGS cluster tree of a scene")
    add_model_options(build)
    build.add_argument("--device", default="auto", help="auto (CUDA when available), cpu, cuda or cuda:N")
    build.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    build.set_defaults(run=_cmd_build)
    add_commands(sub)

    synth = sub.add_parser("synth", help="generate a tabletop benchmark scene with ground truth (SAM/CLIP emulated)")
    synth.add_argument("out", help="output folder (must not exist unless --force)")
    synth.add_argument("--seed", type=int, default=0)
    synth.add_argument("--options", metavar="FILE|NAME", default="v2",
                       help="JSON object of SynthOptions fields (the emulation's rates), or the name of one shipped "
                            "with the package: v2 (default: Gaussians as a trained 3DGS leaves them, a room, "
                            "floaters, SAM's and CLIP's traits), v1 (the first emulation, its scenes bit for bit); a "
                            "file's missing fields take v1's values; the flags below win over it")
    synth.add_argument("--size", type=int, help="Gaussians (10000..5000000; default 200000)")
    synth.add_argument("--views", type=int, help="training views (default 100)")
    synth.add_argument("--eval-views", type=int, help="held-out evaluation views (default 8)")
    synth.add_argument("--width", type=int, help="image width (default 320)")
    synth.add_argument("--height", type=int, help="image height (default 240)")
    synth.add_argument("--objects", help="comma-separated subset of the objects (default: all)")
    synth.add_argument("--force", action="store_true", help="replace an existing output folder")
    synth.set_defaults(run=_cmd_synth)

    evaluation = sub.add_parser("eval", help="PairGS, ablations and baselines against ground truth (pairgs synth scenes)")
    evaluation.add_argument("scenes", nargs="*", help="scene folders made by pairgs synth")
    evaluation.add_argument("--out", required=True, help="folder for results.json, report.md and the PNGs")
    evaluation.add_argument("--methods", help="comma-separated subset of the methods (default: all)")
    evaluation.add_argument("--suite", choices=SUITES, help="also generate (or reuse) a suite's scenes")
    evaluation.add_argument("--scene-dir", help="where suite scenes are generated (default: a temp folder)")
    evaluation.set_defaults(run=_cmd_eval)

    lifecycle = sub.add_parser("lifecycle", help="drive a running pairgs node's lifecycle (as ros2 lifecycle does)",
                               description="Run a lifecycle transition on a running pairgs_node, or print its state.")
    lifecycle.add_argument("action", choices=TRANSITIONS + ("get",), help="a transition, or get: print the state")
    lifecycle.add_argument("--node", default="/pairgs", help="the node's full name (default: /pairgs)")
    lifecycle.add_argument("--timeout", type=number(Interval("float", 0, closed="neither")), default=600.0,
                           help="seconds to wait for the transition (configure waits for the build)")
    lifecycle.set_defaults(run=_cmd_lifecycle)

    ask = sub.add_parser("ask", help="ask a running pairgs node for a text (as ros2 topic pub does), print the answer",
                         description="Publish TEXT on the node's ~/query, wait for its answer on ~/status and "
                                     "~/target, print it and optionally write the target cloud.")
    ask.add_argument("text", help="the query: plain text, or a JSON request such as '{\"text\": \"mug\", "
                                  "\"mode\": \"plural\"}'")
    ask.add_argument("--node", default="/pairgs", help="the node's full name (default: /pairgs)")
    ask.add_argument("--out", help="write the target's points (x, y, z in the node's frame_id) to this PLY")
    ask.add_argument("--timeout", type=number(Interval("float", 0, closed="neither")), default=30.0,
                     help="seconds to wait for the node and its answer (default 30)")
    ask.add_argument("--json", action="store_true", help="print the answer (the status's last_query) as JSON")
    ask.set_defaults(run=_cmd_ask)
    registration = sub.add_parser(
        "register", help="the scene's scale and its tf2 transform to the robot, from 3 or more point pairs",
        description="Fit scene -> robot (scale, rotation, translation) to point pairs picked in the scene and "
                    "measured on the robot; print the node's parameters and the static_transform_publisher "
                    "command. PAIRS: one pair a line, 'px py pz qx qy qz' (scene, robot); '#' comments.")
    registration.add_argument("pairs", help="the pairs file")
    registration.add_argument("--frame", default="base_link", help="the robot frame the points were measured in "
                                                                   "(default: base_link)")
    registration.add_argument("--child-frame", default="pairgs_scene",
                              help="the node's frame_id (default: pairgs_scene)")
    registration.add_argument("--json", action="store_true", help="scale, rotation, translation and residuals as JSON")
    registration.set_defaults(run=_cmd_register)

    demo = sub.add_parser("demo", help="run the node on the toy tabletop and ask it for objects, parts, plurals")
    demo.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    demo.set_defaults(run=_cmd_demo)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv: Optional[List[str]] = None) -> int:
    # Paths from the command line may hold undecodable bytes (surrogates): print them escaped,
    # as stderr already does, rather than fail on them.
    if hasattr(sys.stdout, "reconfigure"):
        sys.stdout.reconfigure(errors="backslashreplace")
    with warnings.catch_warnings():
        # Entering resets which warnings were already shown: each is said once per command
        # (also when main() runs again in one process), as one line; the caller's settings return.
        warnings.showwarning = _one_line_warning
        # numba says so whenever the machine's TBB is older than it likes; it then uses its other
        # threading layers, and the user can do nothing about it.
        warnings.filterwarnings("ignore", message="The TBB threading layer requires")
        try:
            args = build_parser().parse_args(argv)
            return args.run(args)
        except PairGSError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("error: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
