"""The scene suites of ``pairgs eval --suite``: which seeds and sizes, generated on first use."""

from __future__ import annotations

import os
import tempfile
from typing import List

from ..encoders import TextEncoder
from ..errors import PairGSError

#: ``ci``: one tiny scene that checks the machinery (it measures nothing); ``regression``: the
#: mid-size scene of the test suite's quality check; ``dev``: the seeds methods are tuned on;
#: ``fresh``: seeds kept apart to check the dev figures on scenes nobody tuned on.
SUITES = {
    "ci": {"seeds": [0], "options": {"n_gaussians": 15000, "train_views": 12, "eval_views": 2, "width": 128,
                                     "height": 96}},
    "regression": {"seeds": [5], "options": {"n_gaussians": 100000, "train_views": 60, "eval_views": 4}},
    "dev": {"seeds": list(range(8)), "options": {}},
    "fresh": {"seeds": list(range(100, 108)), "options": {}},
}


def suite_scenes(suite: str, folder: str, encoder: TextEncoder) -> List[str]:
    """Generate (or reuse) the suite's scenes under ``folder``."""
    from ..synthetic.options import SynthOptions
    from ..synthetic.tabletop import generate

    if suite not in SUITES:
        raise PairGSError(f"unknown suite {suite!r}; choose one of {', '.join(SUITES)}")
    spec = SUITES[suite]
    paths = []
    for seed in spec["seeds"]:
        path = os.path.join(folder, f"{suite}_seed{seed}")
        if not os.path.isfile(os.path.join(path, "queries.json")):
            generate(path, seed=seed, options=SynthOptions(**spec["options"]), encoder=encoder, force=True)
        paths.append(path)
    return paths


def default_suite_folder() -> str:
    return os.path.join(tempfile.gettempdir(), "pairgs-bench-scenes")
