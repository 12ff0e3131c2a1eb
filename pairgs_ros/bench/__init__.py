"""The speed benchmarks: tools around the library, never imported by it.

``python -m pairgs_ros.bench`` runs them (see :mod:`pairgs_ros.bench.perf`).
"""
