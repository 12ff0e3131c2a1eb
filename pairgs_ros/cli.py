"""``pairgs``: the command-line entry point.

Every sub-command reports bad input as one line ``error: <file>: <what is wrong>`` on stderr
and exits with status 2; warnings are one line each, ``warning: ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from typing import Callable, Dict, List, Optional

from .errors import PairGSError


def _cmd_inspect(args: argparse.Namespace) -> int:
    from .summary import format_summary, summarize_path

    summary = summarize_path(args.path)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    import os

    from .summary import format_summary, summarize_path
    from .toy import make_toy_scene, write_toy_scene

    scene_dir = os.path.join(args.out, "toy_scene")
    if not os.path.isfile(os.path.join(scene_dir, "cameras.json")):
        print(f"generating the toy tabletop in {scene_dir}")
        write_toy_scene(make_toy_scene(seed=0), scene_dir)
    print(format_summary(summarize_path(scene_dir)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pairgs", description="PairGS: open-vocabulary segmentation of 3D Gaussian Splatting scenes.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    inspect = sub.add_parser("inspect", help="summarise a PLY, cameras.json, COLMAP model or scene folder",
                             description="Print counts, SH degree, bounding box, opacity/scale statistics, "
                                         "cameras, feature levels and masks per view.")
    inspect.add_argument("path", help="a .ply, a cameras.json, a COLMAP cameras.bin/.txt or model folder, "
                                      "or a scene folder")
    inspect.add_argument("--json", action="store_true", help="print one JSON object")
    inspect.set_defaults(run=_cmd_inspect)
    demo = sub.add_parser("demo", help="generate (or reuse) the toy tabletop scene and inspect it")
    demo.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    demo.set_defaults(run=_cmd_demo)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.showwarning = _one_line_warning
    try:
        return args.run(args)
    except PairGSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
