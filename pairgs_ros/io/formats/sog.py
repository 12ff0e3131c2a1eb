"""PlayCanvas SOG, version 2: a ``meta.json`` and lossless WebP planes, as a folder or a ``.sog``
zip bundle of the same files.

Each plane is an RGBA image holding one texel per splat (row-major, splat i at texel i); its
meta entry names its files and the numbers that undo its quantisation. The layout is that of
PlayCanvas's reference reader (splat-transform ``read-sog.ts``; playcanvas/engine's SOG parser).

Quantisation undone here:

* position (``means_l``, ``means_u``): 16 bits per axis (low and high byte in two planes),
  linear between ``mins`` and ``maxs`` of ``sign(v)·ln(|v| + 1)``; so the step is finer near
  the origin and coarser far from it;
* rotation (``quats``): "smallest three": alpha 252–255 names the largest of (w, x, y, z),
  R, G, B are the other three as 8 bits in [-1/√2, 1/√2]; the largest is rebuilt from unit
  length (a texel with another alpha is no rotation: that splat is dropped and counted);
* log scale (``scales``): one byte per axis indexing a 256-entry ``codebook`` (1-D k-means of
  all log scales);
* colour (``sh0``): one byte per channel indexing a 256-entry ``codebook`` of ``f_dc``
  values; alpha is the opacity, 8 bits linear in [0, 1];
* SH rest (``shN``, optional): a 16-bit label per splat (R + 256·G of ``shN_labels``) picks a
  palette entry of ``shN_centroids`` (64 entries per row, one texel per coefficient); each
  texel's R, G, B byte indexes a 256-entry ``codebook``. So each splat's view-dependent colour
  is replaced by its k-means cluster centre (at most 65,536 distinct ones).

Lost: anything finer than those steps, and each splat's own SH rest; splats are in the
writer's order (sorted along a Morton curve). WebP planes must be lossless (a lossy plane would
silently garble indices, so it is refused); Pillow decodes lossless WebP to the exact bytes.

Legacy SOG version 1 (no ``version`` key) is refused with a one-line error. A bundle is read
in memory, never extracted: members are looked up by the plain file names ``meta.json``
gives, and the member count and sizes are bounded.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import struct
import zipfile
from typing import Callable, Dict, List

import numpy as np

from ...errors import PairGSError, PathLike
from ..jsonfile import parse_json
from ..scene import GaussianScene, scene_from_parameters
from .common import opacity_logits, read_bytes
from .sniff import SOG_META

#: bounds on what a SOG may make this reader load
MAX_META_BYTES = 64 << 20
MAX_PLANE_BYTES = 2 << 30
MAX_BUNDLE_MEMBERS = 64
_SH_COEFFS = {1: 3, 2: 8, 3: 15}


def _plain_name(name, where: str, path: str) -> str:
    """A file name from meta.json that stays inside its folder or bundle."""
    if (not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name
            or "\0" in name):
        raise PairGSError(f"meta.json {where}: {name!r} is not a plain file name", path)
    return name


def _bundle_reader(path: str, stack: contextlib.ExitStack) -> Callable[[str, int], bytes]:
    """A function reading a member of the ``.sog`` zip at ``path``, in memory, bounded; the
    bundle closes with ``stack``."""
    try:
        bundle = stack.enter_context(zipfile.ZipFile(path))
    except FileNotFoundError:
        raise PairGSError("no such file", path) from None
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise PairGSError(f"not a readable .sog zip bundle ({exc})", path) from None
    members = bundle.infolist()
    if len(members) > MAX_BUNDLE_MEMBERS:
        raise PairGSError(f"zip bundle has {len(members)} members (a SOG has about 8; at most "
                          f"{MAX_BUNDLE_MEMBERS} are accepted)", path)
    by_name = {info.filename: info for info in members}

    def read(name: str, limit: int) -> bytes:
        info = by_name.get(name)
        if info is None:
            raise PairGSError(f"zip bundle has no member {name!r}", path)
        if info.file_size > limit:
            raise PairGSError(f"bundle member {name} declares {info.file_size} bytes, over the "
                              f"{limit >> 20} MiB accepted", path)
        try:
            with bundle.open(info) as member:
                data = member.read(limit + 1)
        except (zipfile.BadZipFile, RuntimeError, OSError, ValueError, EOFError) as exc:
            raise PairGSError(f"bundle member {name} is unreadable ({exc})", path) from None
        if len(data) > limit:
            raise PairGSError(f"bundle member {name} inflates past {limit >> 20} MiB", path)
        return data

    return read


def _folder_reader(folder: str) -> Callable[[str, int], bytes]:
    def read(name: str, limit: int) -> bytes:
        return read_bytes(os.path.join(folder, name), limit)

    return read


def _is_lossless_webp(data: bytes) -> bool:
    """Whether a WebP holds a lossless (VP8L) bitstream: its RIFF chunks, walked by hand
    because Pillow does not say which codec a WebP used."""
    if len(data) < 12 or data[:4] != b"RIFF" or data[8:12] != b"WEBP":
        return False
    offset, lossless = 12, False
    while offset + 8 <= len(data):
        fourcc, size = data[offset:offset + 4], struct.unpack_from("<I", data, offset + 4)[0]
        if fourcc == b"VP8 ":
            return False
        lossless |= fourcc == b"VP8L"
        offset += 8 + size + (size & 1)
    return lossless


def _decode_plane(data: bytes, name: str, path: str, min_texels: int, width=None, height=None) -> np.ndarray:
    """(H·W, 4) uint8 texels of a lossless WebP plane, row-major."""
    from PIL import Image, UnidentifiedImageError

    if not _is_lossless_webp(data):
        raise PairGSError(f"plane {name} is not a lossless WebP (SOG planes must be lossless)", path)
    try:
        image = Image.open(io.BytesIO(data))
        w, h = image.size
        if (width is not None and w != width) or (height is not None and h != height):
            raise PairGSError(f"plane {name} is {w}x{h}, expected {width or w}x{height or h}", path)
        # Bound the decode: a SOG plane has about one texel per splat (rows padded to 4).
        if w * h < min_texels or w * h > 2 * min_texels + 4 * (w + h) + 4096:
            raise PairGSError(f"plane {name} is {w}x{h} for {min_texels} entries", path)
        texels = np.asarray(image.convert("RGBA"), dtype=np.uint8)
    except PairGSError:
        raise
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as exc:
        raise PairGSError(f"plane {name} is not a readable WebP ({exc})", path) from None
    return texels.reshape(-1, 4)


def _entry(meta: Dict, key: str, path: str, optional: bool = False):
    value = meta.get(key)
    if value is None and optional:
        return None
    if not isinstance(value, dict) or not isinstance(value.get("files"), list):
        raise PairGSError(f"meta.json has no valid '{key}' entry (an object with 'files')", path)
    return value


def _numbers(entry: Dict, key: str, length: int, where: str, path: str) -> np.ndarray:
    values = entry.get(key)
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.zeros(0)
    if array.shape != (length,) or not np.isfinite(array).all():
        raise PairGSError(f"meta.json {where}.{key} must be {length} finite numbers", path)
    return array


def _files(entry: Dict, count: int, where: str, path: str) -> List[str]:
    files = entry["files"]
    if len(files) < count:
        raise PairGSError(f"meta.json {where}.files names {len(files)} file(s), expected {count}", path)
    return [_plain_name(name, f"{where}.files", path) for name in files[:count]]


def _quats(texels: np.ndarray) -> np.ndarray:
    """(N, 4) (w, x, y, z) from smallest-three texels; zero where the tag is not 252–255."""
    tag = texels[:, 3].astype(np.int64)
    small = (texels[:, :3].astype(np.float64) / 255.0 * 2.0 - 1.0) / math.sqrt(2.0)
    rebuilt = np.sqrt(np.maximum(0.0, 1.0 - (small ** 2).sum(axis=1)))
    quats = np.zeros((len(texels), 4))
    for largest in range(4):
        rows = tag == 252 + largest
        others = [i for i in range(4) if i != largest]
        quats[np.ix_(rows, others)] = small[rows]
        quats[rows, largest] = rebuilt[rows]
    return quats


def read_sog(path: PathLike) -> GaussianScene:
    """Read a SOG v2 scene: a folder holding ``meta.json``, that ``meta.json``, or a ``.sog`` bundle."""
    path = os.fspath(path)
    with contextlib.ExitStack() as stack:
        if os.path.isdir(path):
            read, meta_name = _folder_reader(path), SOG_META
        elif path.endswith(".json"):
            read, meta_name = _folder_reader(os.path.dirname(path) or "."), os.path.basename(path)
        else:
            read, meta_name = _bundle_reader(path, stack), SOG_META
        return _decode(read, read(meta_name, MAX_META_BYTES), path)


def sog_files(path: PathLike) -> List[str]:
    """The files a SOG is read from, in a fixed order: its ``meta.json`` and the planes it names
    (of a folder or a ``meta.json``), or the ``.sog`` bundle itself."""
    path = os.fspath(path)
    meta_path = os.path.join(path, SOG_META) if os.path.isdir(path) else path
    if not meta_path.endswith(".json"):
        return [path]
    try:
        with open(meta_path, "r", encoding="utf-8") as handle:
            meta = json.load(handle)
    except (OSError, ValueError, RecursionError):
        return [meta_path]  # unreadable: reading the splat reports what is wrong
    entries = meta.values() if isinstance(meta, dict) else ()
    names = {name for entry in entries if isinstance(entry, dict) and isinstance(entry.get("files"), list)
             for name in entry["files"] if isinstance(name, str) and name and os.path.basename(name) == name}
    folder = os.path.dirname(meta_path)
    planes = [os.path.join(folder, name) for name in sorted(names)]
    return [meta_path] + [plane for plane in planes if os.path.isfile(plane)]


def _decode(read: Callable[[str, int], bytes], raw: bytes, path: str) -> GaussianScene:
    """The scene of a SOG whose meta.json is ``raw`` and whose planes ``read`` returns."""
    meta = parse_json(raw, path, "meta.json")
    if not isinstance(meta, dict):
        raise PairGSError("meta.json is not a JSON object", path)
    version = meta.get("version")
    if version is None:
        raise PairGSError("SOG version 1 (no 'version' in meta.json) is not supported; re-export "
                          "it as SOG v2 or PLY with splat-transform", path)
    if version != 2:
        raise PairGSError(f"SOG version {version!r} is not supported (version 2 is)", path)
    count = meta.get("count")
    if not isinstance(count, int) or isinstance(count, bool) or count < 0:
        raise PairGSError("meta.json 'count' must be a non-negative integer", path)
    if count == 0:
        raise PairGSError("zero splats", path)

    def plane(name: str, entries: int = count, **size) -> np.ndarray:
        return _decode_plane(read(name, MAX_PLANE_BYTES), name, path, entries, **size)[:entries]

    means_entry = _entry(meta, "means", path)
    low_name, high_name = _files(means_entry, 2, "means", path)
    mins = _numbers(means_entry, "mins", 3, "means", path)
    maxs = _numbers(means_entry, "maxs", 3, "means", path)
    low, high = plane(low_name), plane(high_name)
    quantised = (low[:, :3].astype(np.float64) + 256.0 * high[:, :3]) / 65535.0
    span = np.where(maxs - mins == 0, 1.0, maxs - mins)
    logged = mins + span * quantised
    means = np.sign(logged) * np.expm1(np.abs(logged))

    quats = _quats(plane(_files(_entry(meta, "quats", path), 1, "quats", path)[0]))

    scales_entry = _entry(meta, "scales", path)
    scale_book = _numbers(scales_entry, "codebook", 256, "scales", path)
    log_scales = scale_book[plane(_files(scales_entry, 1, "scales", path)[0])[:, :3]]

    sh0_entry = _entry(meta, "sh0", path)
    colour_book = _numbers(sh0_entry, "codebook", 256, "sh0", path)
    sh0 = plane(_files(sh0_entry, 1, "sh0", path)[0])
    f_dc = colour_book[sh0[:, :3]]
    logits = opacity_logits(sh0[:, 3] / 255.0)

    rest = np.zeros((count, 0, 3))
    shn_entry = _entry(meta, "shN", path, optional=True)
    if shn_entry is not None:
        bands, palette = shn_entry.get("bands"), shn_entry.get("count")
        if bands not in _SH_COEFFS or not isinstance(palette, int) or not 0 < palette <= 65536:
            raise PairGSError("meta.json shN needs 'bands' 1..3 and 'count' 1..65536", path)
        coeffs = _SH_COEFFS[bands]
        sh_book = _numbers(shn_entry, "codebook", 256, "shN", path)
        centroid_name, label_name = _files(shn_entry, 2, "shN", path)
        rows = math.ceil(palette / 64)
        centroids = _decode_plane(read(centroid_name, MAX_PLANE_BYTES), centroid_name, path,
                                  rows * 64 * coeffs, width=64 * coeffs, height=rows)
        label_texels = plane(label_name)
        labels = label_texels[:, 0].astype(np.int64) + 256 * label_texels[:, 1].astype(np.int64)
        if labels.max() >= palette:
            raise PairGSError(f"{int((labels >= palette).sum())} splats refer to shN palette entries beyond "
                              f"its {palette}", path)
        # Palette entry L is row L // 64, texels (L % 64)·coeffs + j: the layout is already
        # row-major by entry, so entry L's coefficients are texels L·coeffs .. L·coeffs + coeffs-1.
        palette_values = sh_book[centroids[: palette * coeffs, :3]].reshape(palette, coeffs, 3)
        rest = palette_values[labels]
    sh = np.concatenate([f_dc[:, None, :], rest], axis=1)
    return scene_from_parameters(path, means, quats, log_scales, logits, sh)
