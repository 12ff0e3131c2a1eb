"""Splat file formats: the table of them (``registry``), telling them apart by content
(``sniff``), and the readers of those other than the INRIA PLY, one module per format.

:func:`pairgs_ros.io.gaussians.read_gaussians` detects a file's format and calls its reader.
Each reader's docstring states the quantisation it undoes and what is lost.
"""
