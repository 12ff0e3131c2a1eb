"""Benchmarks (scripts, not tests): ``python -m pairgs_ros.bench {ply,raster,pipeline,node,real-scale,all} [--out DIR]``.

Each case (:mod:`.cases`, :mod:`.real_scale`) runs in its own process so that its peak RSS is
its own. Results are printed as a table, written to ``DIR/<name>.json`` and drawn as
``DIR/<name>.png`` (:mod:`.report`).

``real-scale`` builds a scene of real size, full PairGS and PairGS-Fast, on ``--device``: a
generated tabletop (``pairgs synth``: 1 M Gaussians, 150 views, masks at 960 × 720 by default),
or with ``--gaussians FILE`` a real splat file tiled to ``--size`` (default: as it is), seen by
rings of cameras and with masks from a cheap segmentation of its renders (a timing workload,
not a quality one: :mod:`.real_gaussians`). The scene is made before the clock starts (a
generated one is reused with ``--scene DIR``). ``raster --gaussians FILE`` times the
rasterizer alone on that file (tiled to ``--size``) at ``--width`` × ``--height``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Dict

from ..io.atomic import atomic_write_text
from .cases import CASES
from .real_gaussians import case_raster_gaussians
from .real_scale import REAL_SCALE, case_real_scale, compare_table, real_scale, size_label
from .report import markdown, plot_group
from .runner import machine, peak_rss_mb, run_isolated


def _run_case(name: str, args) -> Dict:
    if name == "real-scale":
        result = case_real_scale(args.scene, args.variant, args.device)
        result["peak_rss_gb"] = peak_rss_mb() / 1024
        return result
    if name == "raster-gaussians":
        result = case_raster_gaussians(args.gaussians, args.size, args.width, args.height)
        result["peak_rss_mb"] = peak_rss_mb()
        return result
    for group in CASES.values():
        if name in group:
            result = group[name]()
            result["peak_rss_mb"] = peak_rss_mb()
            return result
    raise SystemExit(f"error: unknown case {name!r}")


def _raster_gaussians(args) -> int:
    """``raster --gaussians FILE``: the rasterizer alone on a real splat file, in its own process."""
    from ..io.gaussians import detect_format

    detect_format(args.gaussians)  # a missing or unreadable file stops here, in one line
    os.makedirs(args.out, exist_ok=True)
    where = machine()
    print(f"machine: {where}")
    extra = ["--gaussians", args.gaussians, "--width", str(args.width), "--height", str(args.height)]
    result = run_isolated("raster-gaussians", extra + (["--size", str(args.size)] if args.size else []))
    stem = os.path.splitext(os.path.basename(args.gaussians.rstrip(os.sep)))[0]
    result = {"case": f"raster_{stem}_{size_label(result['gaussians'])}_{args.width}x{args.height}", **result}
    print(json.dumps(result))
    atomic_write_text(os.path.join(args.out, "raster.json"), json.dumps({"machine": where, "results": [result]},
                                                                        indent=1))
    plot_group(os.path.join(args.out, "raster.png"), f"raster — {where}", "raster", [result])
    return 0


def main(argv=None) -> int:
    from ..errors import PairGSError

    try:
        return _main(argv)
    except PairGSError as exc:  # bad input (e.g. --gaussians): one line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _main(argv) -> int:
    # Idle OpenMP threads sleep instead of spinning: on a machine shared with other work a
    # spinning thread takes the CPU its busy sibling needs (docs/performance.md); set before
    # numba's and torch's OpenMP runtimes start.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    parser = argparse.ArgumentParser(prog="python -m pairgs_ros.bench", description=__doc__)
    parser.add_argument("group", nargs="?", choices=sorted(CASES) + ["real-scale", "all", "report", "compare"],
                        default="all", help="a group of cases, all of them, 'report' (markdown tables of what --out "
                        "holds) or 'compare' (real-scale runs under --out beside --baseline)")
    parser.add_argument("--baseline", action="append",
                        help="compare: a real_scale.json to put beside the runs (repeatable; default "
                        "docs/bench/real_scale.json)")
    parser.add_argument("--table", help="compare: also write the table to this file")
    parser.add_argument("--out", default="bench_out", help="folder for JSON and PNG results")
    scale = parser.add_argument_group("real-scale")
    scale.add_argument("--gaussians", help="a splat file (any readable format) to tile instead of a generated scene; "
                       "also for the raster group")
    scale.add_argument("--size", type=int, help=f"Gaussians (default: {REAL_SCALE['size']:,} generated; a --gaussians "
                       "file as it is)")
    for name in ("views", "width", "height"):
        scale.add_argument(f"--{name}", type=int, default=REAL_SCALE[name])
    scale.add_argument("--device", default="cpu", help="cpu or cuda")
    scale.add_argument("--scene", help="a generated scene folder to reuse (generated there when missing)")
    scale.add_argument("--variant", choices=("full", "fast"), action="append",
                       help="only this variant (repeatable; default both)")
    parser.add_argument("--case", help=argparse.SUPPRESS)  # internal: run one case, print JSON
    args = parser.parse_args(argv)
    if args.case:
        if args.variant:
            args.variant = args.variant[0]
        print(json.dumps(_run_case(args.case, args)))
        return 0
    if args.group == "report":
        print(markdown(args.out))
        return 0
    if args.group == "compare":
        table = compare_table(args.out, args.baseline or [os.path.join("docs", "bench", "real_scale.json")])
        print(table)
        if args.table:
            atomic_write_text(args.table, table + "\n")
        return 0
    if args.group in ("real-scale", "all"):
        size = args.size or (None if args.gaussians else REAL_SCALE["size"])
        real_scale(args.out, size, args.views, args.width, args.height, device=args.device, scene=args.scene,
                   variants=tuple(args.variant or ("full", "fast")), gaussians=args.gaussians)
        if args.group == "real-scale":
            return 0
    if args.group == "raster" and args.gaussians:
        return _raster_gaussians(args)
    groups = sorted(CASES) if args.group == "all" else [args.group]
    os.makedirs(args.out, exist_ok=True)
    where = machine()
    print(f"machine: {where}")
    for group in groups:
        rows = []
        for name in CASES[group]:
            result = {"case": name, **run_isolated(name)}
            rows.append(result)
            print(json.dumps(result))
        summary = {"machine": where, "results": rows}
        atomic_write_text(os.path.join(args.out, f"{group}.json"), json.dumps(summary, indent=1))
        plot_group(os.path.join(args.out, f"{group}.png"), f"{group} — {where}", group, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
