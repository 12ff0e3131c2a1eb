"""The ``pairgs`` commands that read a scene's built models: ``query``, ``tree`` and ``models``.

A scene remembers the parameters it was built with: these commands take its newest cached
model's parameters, with the ones given on the command line over them
(:func:`pairgs_ros.pipeline.remembered_params`). ``query`` answers one text or many (``TEXT ...``
or ``--queries FILE``) with one load of the model and the text encoder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
import warnings
from typing import Dict, List, Optional

from .errors import PairGSError


def given_params(args: argparse.Namespace) -> Dict:
    """The model parameters given on the command line (--variant, --level, --param), by name."""
    from .params import short_repr

    values = {name: value for name, value in (("variant", args.variant), ("feature_level", args.level))
              if value is not None}
    for item in args.param or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise PairGSError(f"--param {short_repr(item)}: expected NAME=VALUE")
        try:
            values[key] = json.loads(raw)
        except (json.JSONDecodeError, RecursionError):
            values[key] = raw  # a word (edge_mode=mutual); the parameter's check judges it
    return values


def scene_params(args: argparse.Namespace):
    """The parameters of the scene's model: those it was last built with, the given ones over them."""
    from .io.discovery import discover
    from .params import PairGSParams
    from .pipeline import remembered_params

    given = given_params(args)
    PairGSParams.from_dict(given)  # a bad value is refused before the scene is read
    return remembered_params(discover(args.scene), args.cache_dir, given)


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

    target = TargetOptions(target_complete=not args.no_complete, target_min_opacity=args.target_min_opacity, target_drop_unseen=not args.keep_unseen,
                           target_outlier_k=args.outlier_k, target_outlier_std=args.outlier_std,
                           target_voxel=args.voxel, target_max_points=args.max_points)
    return AnswerSettings(query_mode=args.mode, margin=args.margin, min_score=args.min_score,
                          relevancy=args.relevancy, reject_absent=not args.keep_absent,
                          centred=not args.no_centring, target=target)


def _cmd_query(args: argparse.Namespace) -> int:
    from .answer import load_scene
    from .query import parse_request

    settings = _answer_settings(args)
    texts = list(args.text) + (_read_queries(args.queries) if args.queries else [])
    if not texts:
        raise PairGSError("give a query TEXT or --queries FILE")
    if len(texts) > 1 and (args.out or args.png):
        raise PairGSError(f"--out and --png take one query, not {len(texts)}")
    requests = [parse_request(text, mode=settings.query_mode, min_score=settings.min_score)
                for text in texts]  # all checked before loading
    _check_out(args.scene, args.out)
    loaded = load_scene(args.scene, scene_params(args), text_encoder=args.encoder or "auto",
                        clip_checkpoint=args.clip_checkpoint, cache_dir=args.cache_dir, build=False)
    if len(requests) > 1 or args.json:
        for request in requests:  # JSON lines: each answer printed as soon as it is there
            started = time.perf_counter()
            answer = loaded.answer(request, settings)
            print(json.dumps({"query": request.text, **answer.to_dict(),
                              "seconds": round(time.perf_counter() - started, 4)}), flush=True)
        if args.out or args.png:
            _write_answer(args, loaded, answer)
        return 0
    answer = loaded.answer(requests[0], settings)
    _write_answer(args, loaded, answer)
    result, text = answer.result, requests[0].text
    print(f"target: {len(answer.split.target)} Gaussians after the target options, of {len(result.indices)} "
          f"selected (dropped: {answer.split.dropped or 'none'})")
    if not result.nodes:  # rejected as absent, or a part the tree has no node for
        print(f"{text!r}: nothing selected ({result.reason})")
    for node, level, score in zip(result.nodes, result.levels, result.scores):
        print(f"{text!r}: node {node} (level {level}, score {score:.3f}, {loaded.model.tree.size(node)} Gaussians)")
    print("top alternatives: " + ", ".join(f"node {c.node} L{c.level} {c.score:.3f} ({c.size})"
                                           for c in result.alternatives))
    return 0


def _read_queries(path: str) -> List[str]:
    """--queries FILE: one query per line (plain text or a JSON request); blank lines skipped."""
    try:
        with open(path, encoding="utf-8") as handle:
            return [line.strip() for line in handle if line.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise PairGSError(f"cannot read the queries ({getattr(exc, 'strerror', None) or exc})", path) from None


def _check_out(scene: str, out: Optional[str]) -> None:
    """Refuse a --out PLY inside the scene folder: the next build would read it as the scene."""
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

        write_overlay_png(args.png, loaded.scene, _picture_camera(_find_camera(args.scene, args.view)), target,
                          caption=_caption(answer))
    reason = answer.empty_reason
    written = " and ".join(f"{path} ({what})" for path, what in
                           ((args.out, "0 Gaussians"), (args.png, "nothing tinted")) if path)
    if reason is not None and written:
        warnings.warn(f"empty target for {answer.request.text!r} ({reason}); wrote {written}")


def _caption(answer) -> str:
    """What an overlay shows: the query, the best score and the points of the target."""
    result, text = answer.result, answer.request.text
    if answer.empty_reason is not None:
        return f"{text!r}: empty target ({answer.empty_reason})"
    nodes = f", {len(result.nodes)} nodes" if len(result.nodes) > 1 else ""
    return f"{text!r}: score {max(result.scores):.3f}{nodes}, {len(answer.split.target)} points"


def _cmd_tree(args: argparse.Namespace) -> int:
    import numpy as np

    from .io.discovery import discover
    from .io.gaussians import read_gaussians
    from .pipeline import load_cached
    from .raster import overlay, render, save_png

    model = load_cached(args.scene, scene_params(args), cache_dir=args.cache_dir)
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


def _cmd_models(args: argparse.Namespace) -> int:
    from .cache import default_cache_dir, scene_models
    from .io.discovery import discover
    from .params import PairGSParams

    files = discover(args.scene)
    cache_dir = args.cache_dir or default_cache_dir(files)
    models = scene_models(cache_dir, files)
    print(f"{len(models)} model(s) in {cache_dir}" if models else
          f"no model built in {cache_dir}; run 'pairgs build {args.scene}'")
    defaults = PairGSParams().to_dict()
    for index, model in enumerate(models):
        params = model["params"].to_dict()
        changed = " ".join(f"{name}={value!r}" for name, value in params.items() if value != defaults[name])
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(model["mtime"]))
        print(f"{os.path.basename(model['path'])}  {model['bytes'] / 1e6:.1f} MB  {when}  "
              f"{changed or 'default parameters'}{'  (newest: used without flags)' if index == 0 else ''}")
    return 0


def add_model_options(parser: argparse.ArgumentParser) -> None:
    from .io.features import LEVEL_NAMES
    from .params import VARIANTS

    levels = range(len(LEVEL_NAMES))
    parser.add_argument("scene", help="scene folder (point_cloud/, cameras.json or sparse/0, language_features/)")
    parser.add_argument("--variant", choices=VARIANTS,
                        help="full (default): contribution-weighted lifting (PairGS); fast: centre-based (PairGS-Fast)")
    parser.add_argument("--level", type=int, choices=levels, metavar="{" + ",".join(map(str, levels)) + "}",
                        help=f"SAM level of the masks: 0..{levels[-1]} = {'/'.join(LEVEL_NAMES)} (default 0)")
    parser.add_argument("--param", action="append", metavar="NAME=VALUE",
                        help="any other PairGS parameter, e.g. k=10, rho_min=0.5, edge_mode=mutual (query and "
                             "tree: the scene's newest model's, these over them)")
    parser.add_argument("--cache-dir", help="where models are cached (default: SCENE/.pairgs_cache)")


def number(constraint):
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


def add_commands(sub) -> None:
    """The query, tree and models sub-commands."""
    from .params import Interval
    from .query import MODES

    query = sub.add_parser("query", help="select the Gaussians a text names (needs a built model)")
    add_model_options(query)
    query.add_argument("text", nargs="*", help="the queries, e.g. 'red mug' 'a bowl': several are answered with "
                                              "one load, as JSON lines")
    query.add_argument("--queries", metavar="FILE", help="also answer each line of FILE (text or a JSON request)")
    query.add_argument("--mode", choices=MODES, default="auto",
                       help="auto (default): plural for a plural noun phrase such as 'red balls'")
    query.add_argument("--min-score", type=number(Interval("float")), help="select nothing below this score")
    query.add_argument("--margin", type=number(Interval("float", 0, 2)), default=0.05,
                       help="plural mode: score margin below the best (0..2)")
    query.add_argument("--relevancy", action="store_true", help="score by LangSplat relevancy, not cosine")
    query.add_argument("--no-centring", action="store_true",
                       help="score the node features as built, not less the scene's mean node feature (the "
                            "paper's scoring; the absent-object rule is then relevancy >= 0.40)")
    query.add_argument("--keep-absent", action="store_true",
                       help="select the best node even when the absent-object rule says nothing in the scene matches")
    query.add_argument("--encoder", help="text encoder (default: the one the scene's meta.json names)")
    query.add_argument("--clip-checkpoint", help="local OpenCLIP checkpoint file")
    query.add_argument("--json", action="store_true", help="print one JSON object")
    query.add_argument("--out", help="write the selected Gaussians to this PLY")
    query.add_argument("--png", help="write an overlay PNG: the selection tinted over a render")
    query.add_argument("--view", help="camera (image) name for --png (default: the first)")
    grasp = query.add_argument_group("target options (for --out and --png; scene units)")
    grasp.add_argument("--no-complete", action="store_true",
                       help="publish the tree's selection as it is, without the Gaussians the tree left out that "
                            "belong with it")
    grasp.add_argument("--target-min-opacity", type=float, default=0.0, help="drop target Gaussians less opaque")
    grasp.add_argument("--keep-unseen", action="store_true", help="keep target Gaussians that no training view saw")
    grasp.add_argument("--outlier-k", type=int, default=0, help="statistical outlier removal: neighbours (0: off)")
    grasp.add_argument("--outlier-std", type=float, default=2.0,
                       help="statistical outlier removal: standard deviations above the mean distance")
    grasp.add_argument("--voxel", type=float, default=0.0, help="keep one Gaussian per voxel of this edge (0: off)")
    grasp.add_argument("--max-points", type=int, default=0, help="uniform deterministic subsample (0: no limit)")
    query.set_defaults(run=_cmd_query)

    tree = sub.add_parser("tree", help="levels, cluster counts and sizes of a built model")
    add_model_options(tree)
    tree.add_argument("--png", help="write a PNG of the top-level clusters in distinct colours")
    tree.add_argument("--view", help="camera (image) name for --png (default: the first)")
    tree.set_defaults(run=_cmd_tree)

    models = sub.add_parser("models", help="the models cached for a scene: parameters, size, date")
    models.add_argument("scene", help="scene folder")
    models.add_argument("--cache-dir", help="where models are cached (default: SCENE/.pairgs_cache)")
    models.set_defaults(run=_cmd_models)

