"""Generated scenes, the evaluation and the benchmarks: tools around the library, never imported by it.

``python -m pairgs_ros.bench`` runs the speed benchmarks (see :mod:`pairgs_ros.bench.perf`).
"""
