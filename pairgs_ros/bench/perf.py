"""Benchmarks (scripts, not tests): ``python -m pairgs_ros.bench {ply,raster,pipeline,node,real-scale,all} [--out DIR]``.

Each case (:mod:`.cases`, :mod:`.real_scale`) runs in its own process so that its peak RSS is
its own. Results are printed as a table, written to ``DIR/<name>.json`` and drawn as
``DIR/<name>.png`` (:mod:`.report`).

``real-scale`` builds a generated tabletop of real-scene size (``pairgs synth``: 1 M Gaussians,
150 views, masks at 960 × 720 by default), full PairGS and PairGS-Fast, on ``--device``; the
scene is generated once before the clock starts (or reused with ``--scene DIR``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Dict

from ..io.atomic import atomic_write_text
from .cases import CASES
from .real_scale import REAL_SCALE, case_real_scale, compare_table, real_scale
from .report import markdown, plot_group
from .runner import machine, peak_rss_mb, run_isolated


def _run_case(name: str, args) -> Dict:
    if name == "real-scale":
        result = case_real_scale(args.scene, args.variant, args.device)
        result["peak_rss_gb"] = peak_rss_mb() / 1024
        return result
    for group in CASES.values():
        if name in group:
            result = group[name]()
            result["peak_rss_mb"] = peak_rss_mb()
            return result
    raise SystemExit(f"error: unknown case {name!r}")


def main(argv=None) -> int:
    # Idle OpenMP threads sleep instead of spinning: on a machine shared with other work a
    # spinning thread takes the CPU its busy sibling needs (docs/performance.md); set before
    # numba's and torch's OpenMP runtimes start.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    parser = argparse.ArgumentParser(prog="python -m pairgs_ros.bench", description=__doc__)
    parser.add_argument("group", nargs="?", choices=sorted(CASES) + ["real-scale", "all", "report", "compare"],
                        default="all", help="a group of cases, all of them, 'report' (markdown tables of what --out "
                        "holds) or 'compare' (real-scale runs under --out beside --baseline)")
    parser.add_argument("--baseline", default=os.path.join("docs", "bench", "real_scale.json"),
                        help="compare: the real_scale.json to put beside the runs")
    parser.add_argument("--out", default="bench_out", help="folder for JSON and PNG results")
    scale = parser.add_argument_group("real-scale")
    for name, value in REAL_SCALE.items():
        scale.add_argument(f"--{name}", type=int, default=value)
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
        print(compare_table(args.out, args.baseline))
        return 0
    if args.group in ("real-scale", "all"):
        real_scale(args.out, args.size, args.views, args.width, args.height, device=args.device, scene=args.scene,
                   variants=tuple(args.variant or ("full", "fast")))
        if args.group == "real-scale":
            return 0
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
