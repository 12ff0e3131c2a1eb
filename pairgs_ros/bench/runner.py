"""Where a benchmark case runs: in a process of its own, so that its peak RSS is its own, and
on a machine named in one line beside its figures."""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
from typing import Dict


def machine() -> str:
    """One line naming the machine the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import numba
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{cpu}, {os.cpu_count()} cores, numba {numba.get_num_threads()} threads "
            f"(OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}), {gpu}")


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, in MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_isolated(name: str, extra=()) -> Dict:
    """Case ``name`` in a fresh ``python -m pairgs_ros.bench --case`` process; its JSON line. Its
    stderr (progress, warnings, errors) passes through; a failed case stops the run."""
    done = subprocess.run([sys.executable, "-m", "pairgs_ros.bench", "--case", name, *extra],
                          stdout=subprocess.PIPE, text=True)
    if done.returncode != 0:
        raise SystemExit(f"error: benchmark case {name} failed (exit status {done.returncode}; its error is above)")
    return json.loads(done.stdout.strip().splitlines()[-1])
