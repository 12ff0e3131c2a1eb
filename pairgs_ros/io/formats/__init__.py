"""Readers of the splat file formats other than the INRIA PLY, one module per format.

``detect`` tells the formats apart; :func:`pairgs_ros.io.gaussians.read_gaussians` dispatches
to the reader. Each reader's docstring states the quantisation it undoes and what is lost.
"""
