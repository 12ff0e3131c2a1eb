"""pairgs_ros: PairGS open-vocabulary 3D Gaussian segmentation, as a library and a ROS 2 node.

The public API is importable from here; modules load on first use, so ``import pairgs_ros``
stays fast (no torch or numba until a name that needs them is touched)::

    from pairgs_ros import PairGSParams, build, QueryEngine, make_encoder
    model = build("scene/", PairGSParams(variant="fast"))
    result = QueryEngine(model, make_encoder(model.encoder)).query("red mug")

Layout: ``io`` (files), ``raster`` (stage IN), ``graph``/``tree``/``refine``/``query`` (stages SP,
PA, HC, SR, Q; ``cluster_tree`` the tree they share), ``pipeline`` and ``cache`` (wiring), ``ros``
(the node; the only package that imports rclpy); ``synthetic`` (generated scenes), ``eval`` (the
quality benchmark) and ``bench`` (the speed benchmarks) are tools around the library, never
imported by it. ``setup.cfg`` states these rules as import-linter contracts.
"""

from importlib import import_module

__version__ = "0.2.0"

#: public name -> module that defines it
_EXPORTS = {
    "PairGSError": "errors",
    "GaussianScene": "io.scene", "read_ply": "io.scene", "write_ply": "io.scene",
    "read_gaussians": "io.gaussians", "detect_format": "io.gaussians",
    "Camera": "io.cameras", "read_cameras": "io.discovery", "discover": "io.discovery",
    "view_stats": "raster", "render": "raster", "gather_views": "raster",
    "tree_dbscan": "tree", "ClusterTree": "cluster_tree",
    "PairGSParams": "params",
    "SegmentationModel": "cache",
    "build": "pipeline", "load_cached": "pipeline",
    "QueryEngine": "query", "QueryResult": "query", "parse_request": "query",
    "make_encoder": "encoders",
    "Sim3": "transform",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value  # resolved once
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
