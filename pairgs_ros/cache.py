"""The built model and its file: what the pipeline produces, how it is keyed, saved and loaded.

A model file is an ``.npz`` without pickled objects, written atomically (temporary file, then
rename) under ``<cache_dir>/model-<variant>-<tag>.npz``. The tag hashes the parameters and the
scene's identity (its folder), so that scenes sharing one cache folder keep their own models.
Inside, ``key`` hashes the inputs' contents, the parameters and :data:`ALGORITHM_VERSION`: a model
whose inputs, parameters or algorithm changed is stale and is rebuilt.

A model also keeps each input file's content hash with the stat it was taken at, so that a
restart reads a splat file only to parse it, not a second time to hash it: a file is hashed
again when its size, inode, mtime or ctime changed (any write changes the ctime, which no
program can set back), or when it changed too shortly before it was hashed for its timestamps
to tell a later write apart (see :data:`RACY_S`).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import zipfile
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence

import numpy as np

from .cluster_tree import ClusterTree
from .completion import CompletionGraph
from .errors import PairGSError, PathLike
from .io.atomic import atomic_path
from .io.cameras.reader import camera_files
from .io.discovery import SceneFiles
from .io.gaussians import gaussian_files
from .io.npz import read_npz
from .params import PairGSParams

MODEL_FORMAT = "pairgs-model/4"  # 3: per-Gaussian view weight and view centre; 4: input hashes
#: Bumped whenever a change to the method changes the model built from the same inputs.
# 3: PairGS-Fast composites views of 960 × 720 and more at a lower resolution; the completion graph;
# 4: the completion graph's oversized flags; 5: the relation graph leaves out Gaussians no view
# gives a mask, and relates by graph.relation_codes; 6: PairGS-Fast's depth test instead of compositing;
# 7: the completion graph keeps each loose Gaussian's nearest node members (and whether it lies in
# their planes) for completion's comparison, validated on load; 8: the completion graph links the
# loose Gaussians outside the relation graph by position (kept apart from its edges: link_a, link_b).
ALGORITHM_VERSION = "8"
#: A kept hash is trusted only for a file last changed at least this long before it was hashed:
#: file timestamps advance in ticks (FAT's are 2 s long), and a same-size write in the tick of
#: the hash would leave the stat unchanged (git's "racy" files).
RACY_S = 2.0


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
    completion : what target completion reads (:mod:`.completion`); None for a model built
        without a relation graph, whose answers are not completed
    key : the cache key of the inputs and parameters
    input_hashes : {absolute path: {"stat", "hashed_ns", "sha256"}} of the input files, as
        :func:`file_hashes` returns them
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
    completion: Optional[CompletionGraph] = None
    key: str = ""
    input_hashes: Dict[str, dict] = field(default_factory=dict)

    def save(self, path: PathLike) -> None:
        meta = {"format": MODEL_FORMAT, "algorithm": ALGORITHM_VERSION, "encoder": self.encoder,
                "params": self.params.to_dict(), "timings": self.timings, "info": self.info, "key": self.key,
                "inputs": self.input_hashes}
        with atomic_path(path) as tmp:
            np.savez(tmp, model_meta=np.array(json.dumps(meta)), node_features=self.node_features,
                     node_valid=self.node_valid, gaussian_weight=self.gaussian_weight,
                     view_centres=self.view_centres, **self.tree.to_arrays("tree_"),
                     **(self.completion.to_arrays("completion_") if self.completion is not None else {}))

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
            missing = [f"completion_{name}" for name in CompletionGraph.FIELDS if f"completion_{name}" not in arrays]
            # An older version's model may lack some or all of them: its key makes it stale and rebuilt.
            # One of this version lacking one (a version-8 model made before the links were kept
            # apart from the edges, or a damaged file) is a one-line error naming it; a build then
            # rebuilds it, a query asks for 'pairgs build'.
            if missing and meta.get("algorithm") == ALGORITHM_VERSION:
                raise PairGSError(f"model file lacks {missing[0]}", path)
            model = cls(tree=tree, node_features=arrays["node_features"], node_valid=arrays["node_valid"],
                        encoder=meta["encoder"], params=PairGSParams.from_dict(meta["params"]),
                        gaussian_weight=arrays["gaussian_weight"], view_centres=arrays["view_centres"],
                        timings=meta["timings"], info=meta["info"], key=meta["key"], input_hashes=meta["inputs"],
                        completion=None if missing else CompletionGraph.from_arrays(arrays, "completion_"))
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
    out = gaussian_files(files.gaussians, files.gaussians_format) + camera_files(files.cameras, files.cameras_format)
    feats = files.features
    out += sorted(os.path.join(feats, f) for f in os.listdir(feats) if f.endswith((".npy", ".json")))
    folder = next((path for path in out if os.path.isdir(path)), None)
    if folder is not None:
        raise PairGSError("is a folder where a file belongs; remove or rename it", folder)
    return out


def _file_sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 23), b""):
            digest.update(block)
    return digest.hexdigest()


def _stat_key(path: str) -> List[int]:
    st = os.stat(path)
    return [st.st_size, st.st_ino, st.st_dev, st.st_mtime_ns, st.st_ctime_ns]


def _trusted(entry, stat_key: List[int]) -> bool:
    """Whether a kept ``entry`` still holds the hash of a file now of ``stat_key``."""
    return (isinstance(entry, dict) and entry.get("stat") == stat_key and isinstance(entry.get("sha256"), str)
            and isinstance(entry.get("hashed_ns"), int) and entry["hashed_ns"] - max(stat_key[3:]) >= RACY_S * 1e9)


def file_hashes(paths: Sequence[str], kept: Optional[Mapping[str, dict]] = None) -> Dict[str, dict]:
    """Per file, by absolute path in the order given: its content's ``sha256`` with the ``stat``
    (size, inode, device, mtime, ctime) and the time ``hashed_ns`` it was taken at. A file whose
    entry in ``kept`` (an earlier result) still holds is not read again; see the module's docstring."""
    kept = kept if isinstance(kept, Mapping) else {}
    hashes = {}
    for path in paths:
        name = os.path.abspath(path)
        stat_key = _stat_key(path)
        if _trusted(kept.get(name), stat_key):
            hashes[name] = kept[name]
        else:
            hashed_ns = time.time_ns()  # before reading: a write during the read then reads as racy
            hashes[name] = {"stat": stat_key, "hashed_ns": hashed_ns, "sha256": _file_sha256(path)}
    return hashes


def _params_json(params: PairGSParams) -> str:
    return json.dumps(params.to_dict(), sort_keys=True)


def cache_key(params: PairGSParams, hashes: Mapping[str, dict]) -> str:
    """Hash of the format, the algorithm version, the input files' names (without their folder)
    and contents (``hashes`` as :func:`file_hashes` returns them) and the parameters."""
    digest = hashlib.sha256()
    for part in (MODEL_FORMAT, ALGORITHM_VERSION, *(f"{os.path.basename(path)}\0{entry['sha256']}"
                                                   for path, entry in hashes.items()), _params_json(params)):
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


def scene_models(cache_dir: str, files: SceneFiles) -> List[dict]:
    """The models of this scene in ``cache_dir``, newest first: per model its ``path``,
    ``params`` (PairGSParams), ``encoder``, ``bytes`` and ``mtime``. Files that are not whole
    models, and other scenes' models, are left out."""
    if not os.path.isdir(cache_dir):
        return []
    models = []
    for name in sorted(os.listdir(cache_dir)):
        path = os.path.join(cache_dir, name)
        if not (name.startswith("model-") and name.endswith(".npz") and os.path.isfile(path)):
            continue
        try:
            with np.load(path, allow_pickle=False) as archive:  # reads the metadata only
                meta = json.loads(str(archive["model_meta"]))
            params = PairGSParams.from_dict(meta["params"])
        except (OSError, EOFError, ValueError, KeyError, TypeError, RecursionError, zipfile.BadZipFile, PairGSError):
            continue
        if cache_path(cache_dir, files, params) != path:
            continue
        stat = os.stat(path)
        models.append({"path": path, "params": params, "encoder": meta.get("encoder"), "bytes": stat.st_size,
                       "mtime": stat.st_mtime})
    return sorted(models, key=lambda model: -model["mtime"])
