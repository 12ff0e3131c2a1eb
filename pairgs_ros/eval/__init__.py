"""The quality benchmark (``pairgs eval``): PairGS, its ablations and the baselines on generated
scenes, scored against their ground truth. Never imported by the library."""
