"""The built model and its file: what the pipeline produces, how it is keyed, saved and loaded.

A model file is an ``.npz`` without pickled objects, written atomically (temporary file, then
rename) under ``<cache_dir>/model-<variant>-<tag>.npz``. The tag hashes the parameters and the
scene's identity (its folder), so that scenes sharing one cache folder keep their own models.
Inside, ``key`` hashes the inputs' contents, the parameters and :data:`ALGORITHM_VERSION`: a model
whose inputs, parameters or algorithm changed is stale and is rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np

from .errors import PairGSError, PathLike
from .io.atomic import atomic_path
from .io.cameras.reader import camera_files
from .io.discovery import SceneFiles
from .io.gaussians import gaussian_files
from .io.npz import read_npz
from .params import PairGSParams
from .tree import ClusterTree

MODEL_FORMAT = "pairgs-model/3"  # 3: per-Gaussian view weight and view centre
#: Bumped whenever a change to the method changes the model built from the same inputs.
ALGORITHM_VERSION = "2"


@dataclass
class SegmentationModel:
    """A built scene: the cluster tree and a feature per node.

    Attributes
    ----------
    tree : ClusterTree over the scene's Gaussians
    node_features : (M, D) float32, L2-normalised (zeros where ``node_valid`` is False)
    node_valid : (M,) bool
    encoder : str, the encoder the features belong to (the scene's meta.json), or None
    params : the PairGSParams it was built with
    timings : seconds per stage (IN, SP, PA, HC, SR)
    info : what else was measured (Gaussians, views, edges, λ, …)
    gaussian_weight : (N,) float32
        Σ_v ω_iv, each Gaussian's total contribution to the training views (0 = no view saw it).
    view_centres : (N, 3) float32
        The ω-weighted mean centre of the cameras that saw each Gaussian (zeros where none did):
        the side a Gaussian was seen from, which orients its normal.
    key : the cache key of the inputs and parameters
    """

    tree: ClusterTree
    node_features: np.ndarray
    node_valid: np.ndarray
    encoder: Optional[str]
    params: PairGSParams
    gaussian_weight: np.ndarray
    view_centres: np.ndarray
    timings: Dict[str, float] = field(default_factory=dict)
    info: Dict = field(default_factory=dict)
    key: str = ""

    def save(self, path: PathLike) -> None:
        meta = {"format": MODEL_FORMAT, "encoder": self.encoder, "params": self.params.to_dict(),
                "timings": self.timings, "info": self.info, "key": self.key}
        with atomic_path(path) as tmp:
            np.savez(tmp, model_meta=np.array(json.dumps(meta)), node_features=self.node_features,
                     node_valid=self.node_valid, gaussian_weight=self.gaussian_weight,
                     view_centres=self.view_centres, **self.tree.to_arrays("tree_"))

    @classmethod
    def load(cls, path: PathLike) -> "SegmentationModel":
        """The model in ``path``; PairGSError for any file that is not a whole, readable model
        (an interrupted copy, a flipped bit, a file of something else, a folder)."""
        arrays = read_npz(path)
        try:
            meta = json.loads(str(arrays["model_meta"]))
            if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
                raise PairGSError(f"not a model of format {MODEL_FORMAT}", path)
            tree = ClusterTree.from_arrays(arrays, "tree_")
            model = cls(tree=tree, node_features=arrays["node_features"], node_valid=arrays["node_valid"],
                        encoder=meta["encoder"], params=PairGSParams.from_dict(meta["params"]),
                        gaussian_weight=arrays["gaussian_weight"], view_centres=arrays["view_centres"],
                        timings=meta["timings"], info=meta["info"], key=meta["key"])
        except PairGSError as exc:
            raise exc.with_path(path) from None
        except (KeyError, ValueError, TypeError, AttributeError, RecursionError) as exc:
            # Whole arrays (CRC-checked) that are not this format's: another program's .npz.
            raise PairGSError(f"not a model file ({type(exc).__name__})", path) from None
        if len(model.node_features) != len(tree) or len(model.node_valid) != len(tree) or \
                model.gaussian_weight.shape != (tree.n_points,) or model.view_centres.shape != (tree.n_points, 3):
            raise PairGSError("model arrays disagree with the tree", path)
        return model


def input_files(files: SceneFiles) -> List[str]:
    """The files a model is built from, in a fixed order."""
    out = gaussian_files(files.gaussians) + camera_files(files.cameras)
    feats = files.features
    out += sorted(os.path.join(feats, f) for f in os.listdir(feats) if f.endswith((".npy", ".json")))
    return out


def hash_files(paths: Sequence[str]) -> str:
    """sha256 over the files' names (without their folder) and contents."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(os.path.basename(path).encode() + b"\0")
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 23), b""):
                digest.update(block)
    return digest.hexdigest()


def _params_json(params: PairGSParams) -> str:
    return json.dumps(params.to_dict(), sort_keys=True)


def cache_key(files: SceneFiles, params: PairGSParams) -> str:
    """Hash of the format, the algorithm version, the input files' contents and the parameters."""
    digest = hashlib.sha256()
    for part in (MODEL_FORMAT, ALGORITHM_VERSION, hash_files(input_files(files)), _params_json(params)):
        digest.update(part.encode() + b"\0")
    return digest.hexdigest()


def scene_identity(files: SceneFiles) -> str:
    """The scene's folder (or its PLY when given alone), as an absolute path."""
    return os.path.abspath(files.root or files.gaussians)


def default_cache_dir(files: SceneFiles) -> str:
    """``<scene>/.pairgs_cache`` when the scene folder is writable, else a per-scene folder in
    ``$XDG_CACHE_HOME/pairgs_ros`` (or ~/.cache)."""
    root = files.root or os.path.dirname(os.path.abspath(files.gaussians))
    if os.access(root, os.W_OK):
        return os.path.join(root, ".pairgs_cache")
    base = os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache"))
    return os.path.join(base, "pairgs_ros", hashlib.sha256(os.path.abspath(root).encode()).hexdigest()[:16])


def cache_path(cache_dir: str, files: SceneFiles, params: PairGSParams) -> str:
    """Where the model of this scene and these parameters lives in ``cache_dir``."""
    tag = hashlib.sha256(f"{scene_identity(files)}\0{_params_json(params)}".encode()).hexdigest()[:16]
    return os.path.join(cache_dir, f"model-{params.variant}-{tag}.npz")


def check_cache_dir(cache_dir: str, write: bool = True) -> None:
    """PairGSError when ``cache_dir`` cannot hold models: it, or the nearest of its parents that
    exists, is a file; with ``write``, also when models cannot be written there (checked before a
    build, not after it)."""
    probe = cache_dir
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if probe == cache_dir and not os.path.isdir(probe):
        raise PairGSError("is a file, not a cache folder", cache_dir)
    if not os.path.isdir(probe):
        raise PairGSError(f"cache folder cannot be created: {probe} is a file", cache_dir)
    if write and not os.access(probe, os.W_OK | os.X_OK):
        raise PairGSError("cache folder is not writable", probe)
