"""Generated scenes with ground truth (``pairgs synth`` and the toy tabletop), SAM and CLIP emulated.

Tools around the library for the benchmarks, the demo and the tests; the library never imports them.
"""
