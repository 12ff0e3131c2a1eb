"""``pairgs``: the command-line entry point.

Every sub-command reports bad input as one line ``error: <file>: <what is wrong>`` on stderr
and exits with status 2 (usage errors too); warnings are one line each, ``warning: ...``;
Ctrl-C ends a command with ``error: interrupted`` and status 130. See ``docs/bad-input.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from typing import List, Optional

from .errors import PairGSError


def _cmd_inspect(args: argparse.Namespace) -> int:
    from .io.summary import format_summary, summarize_path

    try:
        summary = summarize_path(args.path)
    except PairGSError as exc:
        if args.json:  # a JSON reader of stdout gets an answer too
            print(json.dumps({"error": str(exc)}))
        raise
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0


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
    options = SynthOptions.from_json(args.options, **overrides) if args.options else SynthOptions(**overrides)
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


def _cmd_preprocess(args: argparse.Namespace) -> int:
    from .preprocess.masks import SamSettings
    from .preprocess.run import PreprocessOptions, format_report, preprocess

    settings = SamSettings(points_per_side=args.points_per_side, crop_layers=args.crop_layers,
                           pred_iou_thresh=args.pred_iou_thresh, stability_thresh=args.stability_thresh)
    options = PreprocessOptions(images=args.images, render_views=args.render_views,
                                sam_checkpoint=args.sam_checkpoint, sam_model=args.sam_model,
                                clip_checkpoint=args.clip_checkpoint, clip_model=args.clip_model,
                                clip_pretrained=args.clip_pretrained, sam=settings, max_side=args.max_side,
                                device=args.device, overwrite=args.overwrite)
    print(format_report(preprocess(args.scene, options)))
    return 0


def _params(args: argparse.Namespace):
    from .params import PairGSParams, short_repr

    values = {"variant": args.variant, "feature_level": args.level}
    for item in args.param or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise PairGSError(f"--param {short_repr(item)}: expected NAME=VALUE")
        try:
            values[key] = json.loads(raw)
        except (json.JSONDecodeError, RecursionError):
            values[key] = raw  # a word (edge_mode=mutual); the parameter's check judges it
    return PairGSParams.from_dict(values)


def _cmd_build(args: argparse.Namespace) -> int:
    from .pipeline import build, format_timings

    model = build(args.scene, _params(args), device=args.device, cache_dir=args.cache_dir,
                  use_cache=not args.no_cache, progress=sys.stderr.isatty())
    info = model.info
    print(format_timings(model))
    print(f"{info['gaussians']} Gaussians, {info['views']} views, {info['edges']} edges, "
          f"{len(model.tree)} tree nodes on {info['device']}; cache: {info.get('cache', 'off')}")
    return 0


def _find_camera(scene: str, name: str):
    from .io.cameras.reader import read_cameras
    from .io.discovery import discover
    from .io.features import image_stem

    files = discover(scene)
    cameras = read_cameras(files.cameras, files.cameras_format)
    if name is None:
        return cameras[0]
    for camera in cameras:
        if camera.name == name or image_stem(camera.name) == image_stem(name):
            return camera
    raise PairGSError(f"no camera named {name!r} (e.g. {cameras[0].name!r})", scene)


def _picture_camera(camera, max_width: int = 1024):
    if camera.width <= max_width:
        return camera
    return camera.scaled(max_width, max(1, round(camera.height * max_width / camera.width)))


def _answer_settings(args: argparse.Namespace):
    from .answer import AnswerSettings
    from .target import TargetOptions

    target = TargetOptions(target_min_opacity=args.target_min_opacity, target_drop_unseen=not args.keep_unseen,
                           target_outlier_k=args.outlier_k, target_outlier_std=args.outlier_std,
                           target_voxel=args.voxel, target_max_points=args.max_points)
    return AnswerSettings(query_mode=args.mode, margin=args.margin, min_score=args.min_score,
                          relevancy=args.relevancy, reject_absent=not args.keep_absent, target=target)


def _cmd_query(args: argparse.Namespace) -> int:
    from .answer import load_scene
    from .query import parse_request

    settings = _answer_settings(args)
    request = parse_request(args.text, mode=settings.query_mode, min_score=settings.min_score)  # before loading
    _check_out(args.scene, args.out)
    loaded = load_scene(args.scene, _params(args), text_encoder=args.encoder or "auto",
                        clip_checkpoint=args.clip_checkpoint, cache_dir=args.cache_dir, build=False)
    answer = loaded.answer(request, settings)
    _write_answer(args, loaded, answer)
    if args.json:
        print(json.dumps(answer.to_dict()))
        return 0
    result, text = answer.result, request.text
    print(f"target: {len(answer.split.target)} Gaussians after the target options, of {len(result.indices)} "
          f"selected (dropped: {answer.split.dropped or 'none'})")
    if not result.match:
        print(f"{text!r}: nothing selected ({result.reason})")
    for node, level, score in zip(result.nodes, result.levels, result.scores):
        print(f"{text!r}: node {node} (level {level}, score {score:.3f}, {loaded.model.tree.size(node)} Gaussians)")
    print("top alternatives: " + ", ".join(f"node {c.node} L{c.level} {c.score:.3f} ({c.size})"
                                           for c in result.alternatives))
    return 0


def _check_out(scene: str, out: Optional[str]) -> None:
    """Refuse a --out PLY inside the scene folder: the next build would read it as the scene."""
    import os

    if out is None:
        return
    root, target = os.path.realpath(scene), os.path.realpath(out)
    if os.path.isdir(root) and os.path.commonpath([root, target]) == root:
        raise PairGSError("is inside the scene folder, where a later build would take it for the scene's splat "
                          "file; write it elsewhere", out)


def _write_answer(args: argparse.Namespace, loaded, answer) -> None:
    """--out: the target Gaussians as a PLY, with their normals; --png: the target tinted over a render."""
    from .io.scene import write_ply

    target = answer.split.target
    if args.out:
        write_ply(dataclasses.replace(loaded.scene.subset(target), normals=loaded.normals[target]), args.out)
    if args.png:
        from .raster import write_overlay_png

        write_overlay_png(args.png, loaded.scene, _picture_camera(_find_camera(args.scene, args.view)), target)
    reason = answer.empty_reason
    written = " and ".join(f"{path} ({what})" for path, what in
                           ((args.out, "0 Gaussians"), (args.png, "nothing tinted")) if path)
    if reason is not None and written:
        warnings.warn(f"empty target for {answer.request.text!r} ({reason}); wrote {written}")


def _cmd_tree(args: argparse.Namespace) -> int:
    import numpy as np

    from .io.discovery import discover
    from .io.gaussians import read_gaussians
    from .pipeline import load_cached
    from .raster import overlay, render, save_png

    model = load_cached(args.scene, _params(args), cache_dir=args.cache_dir)
    tree = model.tree
    print("level  threshold  nodes  members(min/median/max)")
    for level in sorted(set(tree.level.tolist())):
        nodes = np.nonzero(tree.level == level)[0]
        sizes = tree.size()[nodes]
        print(f"{level:5d}  {tree.thresholds[level - 1]:9.3f}  {len(nodes):5d}  "
              f"{sizes.min()}/{int(np.median(sizes))}/{sizes.max()}")
    roots = tree.roots()
    print(f"{len(tree)} nodes, {len(roots)} top-level clusters covering "
          f"{sum(tree.size(r) for r in roots)} of {tree.n_points} Gaussians")
    if args.png:
        files = discover(args.scene)
        scene = read_gaussians(files.gaussians, files.gaussians_format)
        palette = np.random.default_rng(0).uniform(0.15, 1.0, (max(len(roots), 1), 3))
        colors = np.full((len(scene), 3), 0.35, np.float32)
        for index, root in enumerate(roots):
            colors[tree.members(root)] = palette[index]
        camera = _picture_camera(_find_camera(args.scene, args.view))
        rgb, alpha = render(scene, camera, colors=colors)
        save_png(args.png, overlay(rgb, alpha, np.zeros_like(alpha)))
        print(f"wrote {args.png}")
    return 0


def _add_model_options(parser: argparse.ArgumentParser) -> None:
    from .io.features import LEVEL_NAMES
    from .params import VARIANTS

    levels = range(len(LEVEL_NAMES))
    parser.add_argument("scene", help="scene folder (point_cloud/, cameras.json or sparse/0, language_features/)")
    parser.add_argument("--variant", choices=VARIANTS, default=VARIANTS[0],
                        help="full: contribution-weighted lifting (PairGS); fast: centre-based (PairGS-Fast)")
    parser.add_argument("--level", type=int, choices=levels, default=0, metavar="{" + ",".join(map(str, levels)) + "}",
                        help=f"SAM level of the masks: 0..{levels[-1]} = {'/'.join(LEVEL_NAMES)}")
    parser.add_argument("--param", action="append", metavar="NAME=VALUE",
                        help="any other PairGS parameter, e.g. k=10, rho_min=0.5, edge_mode=mutual")
    parser.add_argument("--cache-dir", help="where models are cached (default: SCENE/.pairgs_cache)")


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line, like every other error of the command."""

    def error(self, message: str):
        raise PairGSError(f"{self.prog}: {message} (see {self.prog} --help)")


def _number(constraint):
    """An argparse type: a number checked against ``constraint`` (a params Interval)."""
    def parse(text: str):
        try:
            value = int(text) if constraint.kind == "int" else float(text)
        except ValueError:
            what = "an integer" if constraint.kind == "int" else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        problem = constraint.problem(value)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"{text}: {problem}")
        return value

    parse.__name__ = constraint.kind  # argparse names the type in its messages
    return parse


def build_parser() -> argparse.ArgumentParser:
    from .eval.suites import SUITES
    from .io.formats.registry import describe_inputs
    from .params import DEVICES, Interval
    from .query import MODES
    from .ros import TRANSITIONS

    parser = _Parser(
        prog="pairgs", description="PairGS: open-vocabulary segmentation of 3D Gaussian Splatting scenes.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    inspect = sub.add_parser("inspect", help="summarise a splat file, cameras.json, COLMAP model or scene folder",
                             description="Print counts, SH degree, bounding box, opacity/scale statistics, "
                                         "cameras, feature levels and masks per view.")
    inspect.add_argument("path", help=f"{describe_inputs()}; a cameras.json or transforms.json, a COLMAP "
                                      "cameras.bin/.txt or model folder, or a scene folder")
    inspect.add_argument("--json", action="store_true", help="print one JSON object")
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

    pre = sub.add_parser("preprocess", help="SAM masks and CLIP features of a scene's images (language_features/)",
                         description="LangSplat's preprocessing: SAM masks at four levels (default/s/m/l) and "
                                     "one OpenCLIP feature per mask, written to SCENE/language_features/. "
                                     "Weights are local files; nothing is downloaded. See docs/preprocess.md.")
    pre.add_argument("scene", help="scene folder (its images/, cfg_args' source, or --images DIR)")
    pre.add_argument("--images", help="folder of the images (default: SCENE/images or cfg_args' source)")
    pre.add_argument("--render-views", type=int, metavar="N",
                     help="render N views from the Gaussians (the scene's cameras, else a hemisphere) "
                          "into SCENE/renders/ and use those: for a splat file alone")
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
    _add_model_options(build)
    build.add_argument("--device", default="auto", help="auto (CUDA when available), cpu, cuda or cuda:N")
    build.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    build.set_defaults(run=_cmd_build)

    query = sub.add_parser("query", help="select the Gaussians a text names (needs a built model)")
    _add_model_options(query)
    query.add_argument("text", help="the query, e.g. 'red mug'")
    query.add_argument("--mode", choices=MODES, default="auto",
                       help="auto (default): plural for a plural noun phrase such as 'red balls'")
    query.add_argument("--min-score", type=_number(Interval("float")), help="select nothing below this score")
    query.add_argument("--margin", type=_number(Interval("float", 0, 2)), default=0.05,
                       help="plural mode: score margin below the best (0..2)")
    query.add_argument("--relevancy", action="store_true", help="score by LangSplat relevancy, not cosine")
    query.add_argument("--keep-absent", action="store_true",
                       help="select the best node even when the absent-object rule says nothing in the scene matches")
    query.add_argument("--encoder", help="text encoder (default: the one the scene's meta.json names)")
    query.add_argument("--clip-checkpoint", help="local OpenCLIP checkpoint file")
    query.add_argument("--json", action="store_true", help="print one JSON object")
    query.add_argument("--out", help="write the selected Gaussians to this PLY")
    query.add_argument("--png", help="write an overlay PNG: the selection tinted over a render")
    query.add_argument("--view", help="camera (image) name for --png (default: the first)")
    grasp = query.add_argument_group("target options (for --out and --png; scene units)")
    grasp.add_argument("--target-min-opacity", type=float, default=0.0, help="drop target Gaussians less opaque")
    grasp.add_argument("--keep-unseen", action="store_true", help="keep target Gaussians that no training view saw")
    grasp.add_argument("--outlier-k", type=int, default=0, help="statistical outlier removal: neighbours (0: off)")
    grasp.add_argument("--outlier-std", type=float, default=2.0,
                       help="statistical outlier removal: standard deviations above the mean distance")
    grasp.add_argument("--voxel", type=float, default=0.0, help="keep one Gaussian per voxel of this edge (0: off)")
    grasp.add_argument("--max-points", type=int, default=0, help="uniform deterministic subsample (0: no limit)")
    query.set_defaults(run=_cmd_query)

    tree = sub.add_parser("tree", help="levels, cluster counts and sizes of a built model")
    _add_model_options(tree)
    tree.add_argument("--png", help="write a PNG of the top-level clusters in distinct colours")
    tree.add_argument("--view", help="camera (image) name for --png (default: the first)")
    tree.set_defaults(run=_cmd_tree)

    synth = sub.add_parser("synth", help="generate a tabletop benchmark scene with ground truth (SAM/CLIP emulated)")
    synth.add_argument("out", help="output folder (must not exist unless --force)")
    synth.add_argument("--seed", type=int, default=0)
    synth.add_argument("--options", metavar="FILE",
                       help="JSON object of SynthOptions fields (the emulation's rates); the flags below win over it")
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
    lifecycle.add_argument("--timeout", type=_number(Interval("float", 0, closed="neither")), default=600.0,
                           help="seconds to wait for the transition (configure waits for the build)")
    lifecycle.set_defaults(run=_cmd_lifecycle)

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
