"""LangSplat language features: per-view SAM mask maps and their feature rows.

Layout (LangSplat's ``language_features/``): ``<stem>_s.npy`` is a (4, H, W) integer array, one
map per SAM level (0..3 = default, s, m, l) of *global* row indices into ``<stem>_f.npy``
(rows, D), −1 where no mask covers the pixel. A view's level is returned with local mask ids
0..M−1 and the M matching rows. Files are memory-mapped and never unpickled.

An optional ``meta.json`` next to the files declares the encoder that produced the features,
e.g. ``{"encoder": "openclip:ViT-B-16/laion2b_s34b_b88k", "dim": 512}``; queries must use the same.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import PairGSError, PathLike
from .atomic import atomic_path, atomic_write_text
from .cameras.camera import Camera
from .jsonfile import read_json

LEVEL_NAMES = ("default", "s", "m", "l")
NPY_MAGIC = b"\x93NUMPY"
META_FILE = "meta.json"
#: relative difference of width/height between a mask map and its camera still taken as equal
#: (a resize rounds each side to whole pixels)
ASPECT_TOLERANCE = 0.02


def image_stem(name: str) -> str:
    """``images/frame_001.jpg`` -> ``frame_001``: how views and cameras are matched."""
    return os.path.splitext(os.path.basename(name))[0]


@dataclass(frozen=True)
class FeatureLevel:
    """One view at one SAM level.

    Attributes
    ----------
    mask_ids : (H, W) int32
        Local mask id per pixel, −1 where no mask.
    features : (M, D) float32
        Feature row of each local mask id.
    rows : (M,) int64
        Global row of each local id in the view's ``_f.npy``.
    """

    mask_ids: np.ndarray
    features: np.ndarray
    rows: np.ndarray

    @property
    def n_masks(self) -> int:
        return int(self.rows.shape[0])


def _load_array(path: str) -> np.ndarray:
    try:
        with open(path, "rb") as handle:
            magic = handle.read(len(NPY_MAGIC))
    except FileNotFoundError:
        raise PairGSError("no such file", path) from None
    except OSError as exc:
        raise PairGSError(f"cannot read ({exc.strerror or exc})", path) from None
    if magic != NPY_MAGIC:
        raise PairGSError("not a .npy file (no NumPy header)", path)
    try:
        return np.load(path, mmap_mode="r", allow_pickle=False)
    except ValueError as exc:
        if "object" in str(exc).lower() or "pickle" in str(exc).lower():
            raise PairGSError("holds Python objects, not a numeric array (levels of different sizes?)",
                              path) from None
        raise PairGSError(f"not a readable .npy file ({exc})", path) from None
    except OSError as exc:
        raise PairGSError(f"not a readable .npy file ({exc})", path) from None


@dataclass(frozen=True)
class FeatureView:
    """The two files of one view; validated when opened."""

    stem: str
    segments_path: str
    features_path: str

    @cached_property
    def segments(self) -> np.ndarray:
        """(4, H, W) memory-mapped global row indices."""
        return _load_array(self.segments_path)

    @cached_property
    def features(self) -> np.ndarray:
        """(rows, D) memory-mapped feature table."""
        return _load_array(self.features_path)

    @property
    def shape(self) -> Tuple[int, int]:
        """(H, W) of the mask maps."""
        return tuple(self.segments.shape[1:])

    def validate(self) -> None:
        """Shapes, dtypes and index range; raises PairGSError naming the file."""
        seg, feat = self.segments, self.features
        if seg.ndim != 3 or seg.shape[0] != len(LEVEL_NAMES):
            raise PairGSError(f"shape {seg.shape}, expected (4, H, W): one map per level "
                              f"{'/'.join(LEVEL_NAMES)}", self.segments_path)
        if not np.issubdtype(seg.dtype, np.integer) and not np.issubdtype(seg.dtype, np.floating):
            raise PairGSError(f"dtype {seg.dtype} is not numeric", self.segments_path)
        if feat.ndim != 2 or not np.issubdtype(feat.dtype, np.floating):
            raise PairGSError(f"shape {feat.shape} dtype {feat.dtype}, expected (rows, D) floats",
                              self.features_path)
        if seg.size == 0:
            raise PairGSError("empty mask maps", self.segments_path)
        low, high = float(seg.min()), float(seg.max())
        if np.issubdtype(seg.dtype, np.floating) and not np.all(np.equal(np.mod(seg, 1), 0)):
            raise PairGSError("mask indices are not whole numbers", self.segments_path)
        if low < -1:
            raise PairGSError(f"mask index {low:g} below -1", self.segments_path)
        if high >= feat.shape[0]:
            raise PairGSError(f"mask index {high:g} beyond the {feat.shape[0]} rows of "
                              f"{os.path.basename(self.features_path)}", self.segments_path)
        # A NaN or inf row is a broken preprocessing output: refused, as dropping it would
        # silently turn its masks into "no mask" and change what the build sees.
        finite = np.isfinite(feat).all(axis=1)
        if not finite.all():
            raise PairGSError(f"feature row {int(np.argmin(finite))} holds NaN or inf "
                              f"({int((~finite).sum())} of {len(finite)} rows do)", self.features_path)

    def level(self, level: int) -> FeatureLevel:
        """Local mask ids and feature rows at ``level`` (0..3)."""
        if not 0 <= level < len(LEVEL_NAMES):
            raise PairGSError(f"feature level {level} is not in 0..3")
        global_ids = np.asarray(self.segments[level]).astype(np.int64)
        rows, local = np.unique(global_ids, return_inverse=True)
        local = local.reshape(global_ids.shape).astype(np.int32)
        if rows.size and rows[0] == -1:  # -1 (no mask) sorts first: shift it out of the ids
            rows, local = rows[1:], local - 1
        features = np.asarray(self.features[rows], dtype=np.float32)
        return FeatureLevel(mask_ids=local, features=features, rows=rows)


@dataclass(frozen=True)
class LanguageFeatures:
    """All views of a ``language_features`` folder.

    Attributes
    ----------
    folder : str
    views : list of FeatureView, sorted by stem
    dim : int
        Feature dimension D (the same for every view).
    meta : dict
        Contents of ``meta.json`` (``encoder``, ``dim``), empty when absent.
    """

    folder: str
    views: List[FeatureView]
    dim: int
    meta: Dict = field(default_factory=dict)

    @property
    def encoder(self) -> Optional[str]:
        return self.meta.get("encoder")

    def match(self, cameras: Sequence[Camera]) -> "MatchedViews":
        """Pair views with cameras by image stem; cameras are scaled to the mask resolution.

        Views without a camera and cameras without a view are reported (returned and warned),
        never silently dropped.
        """
        by_stem: Dict[str, Camera] = {}
        for camera in cameras:  # the first camera of a repeated name, as read_cameras warns
            by_stem.setdefault(image_stem(camera.name), camera)
        pairs, unmatched_views = [], []
        for view in self.views:
            camera = by_stem.get(view.stem)
            if camera is None:
                unmatched_views.append(view.stem)
                continue
            height, width = view.shape
            if abs(width / height - camera.width / camera.height) > ASPECT_TOLERANCE * camera.width / camera.height:
                raise PairGSError(f"mask map {width}x{height} has another aspect ratio than camera "
                                  f"{camera.name!r} ({camera.width}x{camera.height}): the masks are not of "
                                  "this camera's image", view.segments_path)
            pairs.append((camera.scaled(width, height), view))
        matched = {view.stem for _, view in pairs}
        unmatched_cameras = [camera.name for camera in cameras if image_stem(camera.name) not in matched]
        if unmatched_views:
            warnings.warn(f"{self.folder}: {len(unmatched_views)} feature view(s) have no camera "
                          f"(e.g. {unmatched_views[0]!r})", stacklevel=2)
        if unmatched_cameras:
            warnings.warn(f"{self.folder}: {len(unmatched_cameras)} camera(s) have no feature view "
                          f"(e.g. {unmatched_cameras[0]!r})", stacklevel=2)
        return MatchedViews(cameras=[c for c, _ in pairs], views=[v for _, v in pairs],
                            unmatched_views=unmatched_views, unmatched_cameras=unmatched_cameras)


@dataclass(frozen=True)
class MatchedViews:
    """Views that have both a camera (scaled to the mask size) and language features."""

    cameras: List[Camera]
    views: List[FeatureView]
    unmatched_views: List[str]
    unmatched_cameras: List[str]


def read_meta(folder: PathLike) -> Dict:
    """The folder's ``meta.json`` (``encoder``, ``dim``), ``{}`` when there is none."""
    path = os.path.join(os.fspath(folder), META_FILE)
    if os.path.isdir(path):
        raise PairGSError("is a folder where a file belongs; remove or rename it", path)
    if not os.path.exists(path):
        return {}
    meta = read_json(path)
    if not isinstance(meta, dict):
        raise PairGSError("expected a JSON object", path)
    return meta


def read_language_features(folder: PathLike) -> LanguageFeatures:
    """Open and validate a LangSplat ``language_features`` folder."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise PairGSError("not a folder", folder)
    names = set(os.listdir(folder))
    views = []
    for name in sorted(names):
        if not name.endswith("_s.npy"):
            continue
        stem = name[: -len("_s.npy")]
        if f"{stem}_f.npy" not in names:
            raise PairGSError(f"has no matching {stem}_f.npy", os.path.join(folder, name))
        views.append(FeatureView(stem, os.path.join(folder, name), os.path.join(folder, f"{stem}_f.npy")))
    orphans = sorted(n for n in names if n.endswith("_f.npy") and f"{n[:-6]}_s.npy" not in names)
    if orphans:
        raise PairGSError(f"has no matching {orphans[0][:-6]}_s.npy", os.path.join(folder, orphans[0]))
    if not views:
        raise PairGSError("no <stem>_s.npy / <stem>_f.npy pairs", folder)
    for view in views:
        view.validate()
    dims = {view.features.shape[1] for view in views}
    if len(dims) > 1:
        raise PairGSError(f"views have different feature dimensions {sorted(dims)}", folder)
    dim = dims.pop()
    meta = read_meta(folder)
    if "dim" in meta and meta["dim"] != dim:
        raise PairGSError(f"declares dim {meta['dim']} but the features have {dim}", os.path.join(folder, META_FILE))
    check_view_runs(meta, [view.stem for view in views], folder)
    return LanguageFeatures(folder=folder, views=views, dim=dim, meta=meta)


def check_view_runs(meta: Dict, stems: Sequence[str], folder: str) -> None:
    """PairGSError when ``meta.json`` records which run wrote each view (``views``, by pairgs
    preprocess) and some view was not written by the run it names (``provenance``): an
    interrupted rerun with other settings or checkpoints, whose features would mix."""
    views = meta.get("views")
    if not isinstance(views, dict):
        return
    other = [stem for stem in stems if views.get(stem) != meta.get("provenance")]
    if other:
        raise PairGSError(f"{len(other)} of {len(stems)} views were not made by the preprocess run this file names "
                          f"(e.g. {other[0]!r}: an interrupted rerun with other settings?); run 'pairgs preprocess' "
                          "again with the same settings to finish it", os.path.join(folder, META_FILE))


def check_levels(views: Sequence[FeatureView], levels: Sequence[FeatureLevel], level: int) -> None:
    """What a build at SAM ``level`` would silently get wrong in these views' masks: an error when
    no mask has a feature with a direction (all-zero rows carry no meaning), one counted warning
    each for views without any mask at ``level`` (they contribute nothing) and for masks whose
    feature is all zero."""
    name = LEVEL_NAMES[level]
    folder = os.path.dirname(views[0].features_path) if views else ""
    zero = [int((~lv.features.any(axis=1)).sum()) for lv in levels]
    masks = sum(lv.n_masks for lv in levels)
    if masks and sum(zero) == masks:
        raise PairGSError(f"every one of the {masks} masks at level {name} has an all-zero feature: the features "
                          "carry no meaning", folder)
    empty = [view.stem for view, lv in zip(views, levels) if lv.n_masks == 0]
    if empty and len(empty) < len(views):
        warnings.warn(f"{folder}: {len(empty)} of {len(views)} views have no mask at level {name} (e.g. "
                      f"{empty[0]}); they contribute nothing", stacklevel=3)
    if sum(zero):
        first = next(view for view, count in zip(views, zero) if count)
        warnings.warn(f"{folder}: {sum(zero)} of {masks} masks at level {name} have an all-zero feature "
                      f"({sum(1 for count in zero if count)} of {len(views)} views, e.g. "
                      f"{os.path.basename(first.features_path)}); they carry no meaning", stacklevel=3)


def write_meta(folder: PathLike, encoder: str, dim: int, **extra) -> None:
    """Write ``meta.json`` declaring the encoder and dimension of a folder's features, and any
    ``extra`` JSON-ready fields (e.g. how they were made)."""
    atomic_write_text(os.path.join(os.fspath(folder), META_FILE),
                      json.dumps({"encoder": encoder, "dim": int(dim), **extra}, indent=2) + "\n")


def write_view(folder: PathLike, stem: str, segments: np.ndarray, features: np.ndarray) -> None:
    """Write one view as ``<stem>_s.npy`` (4, H, W) int32 and ``<stem>_f.npy`` (rows, D) float32."""
    folder = os.fspath(folder)
    segments = np.asarray(segments)
    if segments.ndim != 3 or segments.shape[0] != len(LEVEL_NAMES):
        raise PairGSError(f"segments of view {stem!r} have shape {segments.shape}, expected (4, H, W)")
    for suffix, array in (("_s.npy", segments.astype(np.int32)), ("_f.npy", np.asarray(features, np.float32))):
        with atomic_path(os.path.join(folder, stem + suffix)) as tmp:
            np.save(tmp, array)
