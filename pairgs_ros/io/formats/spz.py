"""Niantic SPZ, versions 2–4.

Versions 2 and 3 are one gzip stream: a 16-byte header (magic ``NGSP``, version, count, SH
degree, fractional bits, flags) then the attribute blocks. Version 4 is a 32-byte plain header,
optional extension records, a table of contents, and one zstd stream per attribute. Blocks, in
order: positions, alphas, colours, scales, rotations, SH. The layout is that of the reference
implementation (nianticlabs/spz ``load-spz.cc``).

Quantisation undone here:

* position: 24-bit signed fixed point per axis with ``fractional bits`` (12 by default:
  steps of 1/4096, range ±2048);
* log scale: 8 bits, ``b / 16 - 10`` (steps of 1/16 in [-10, 5.9]);
* rotation: version 2 stores x, y, z as 8 bits (``b / 127.5 - 1``, w ≥ 0 rebuilt); versions
  3–4 "smallest three": 2 bits name the largest of (x, y, z, w), the other three are a sign
  and 9 bits in [0, 1/√2]; the largest is rebuilt from unit length;
* opacity: 8 bits, linear in [0, 1] (0 and 255 are read half a step inside, see
  :func:`.common.opacity_logits`);
* colour: 8 bits per channel of the SH DC term, ``(b / 255 - 0.5) / 0.15`` (range ±3.33);
* SH rest: 8 bits, ``(b - 128) / 128`` in [-1, 1) (writers keep 5 bits for degree 1 and 4 for
  higher degrees by default). A degree-4 file's fourth band is dropped with a warning
  (this project keeps degree 0–3).

Lost: anything finer than those steps; SH coefficients beyond ±1.

Axes: the SPZ format stores coordinates in RUB (x right, y up, z back; three.js), while a 3DGS
PLY is RDF (x right, y down, z forward): a spec-following writer (the spz library given the
PLY's axes, Niantic's apps, PlayCanvas splat-transform 2.3–2.7) flips y and z when it packs a
PLY, and this reader flips them back, so the same scene as ``.spz`` and as ``.ply`` gives the
same world points. The y and z flips apply to positions, rotations and SH (the reference's
per-coefficient signs). When the file carries the ``SPZ_ADOBE_coordinate_system`` extension,
the axes it states are used instead. Some writers store a PLY's coordinates unchanged instead
(the spz library's ``ply_to_spz`` tool, which passes no axes, and splat-transform 3.x); for
their files pass ``spz_axes="RDF"`` (``pairgs convert --spz-axes RDF``): nothing in such a
file says which way it was written.
"""

from __future__ import annotations

import os
import struct
import warnings
import zlib
from typing import Dict, List, Optional, Tuple

import numpy as np

from ...errors import PairGSError, PathLike
from ..scene import GaussianScene, scene_from_parameters
from .common import opacity_logits, read_bytes

MAGIC = 0x5053474E  # "NGSP", little-endian
COLOR_SCALE = 0.15
#: the coordinate systems of the spz library's enum, by value (1..16)
AXES = ("LDB", "RDB", "LUB", "RUB", "LDF", "RDF", "LUF", "RUF",
        "LFD", "RFD", "LFU", "RFU", "LBD", "RBD", "LBU", "RBU")
_COORDINATE_SYSTEM_EXTENSION = 0xADBE0003
_SH_DIM = (0, 3, 8, 15, 24)  # SH rest coefficients per channel, by degree 0..4
#: A header may not claim more points than this many per compressed byte (the reference's
#: bound: zstd/gzip cannot expand a stream of at least 9 bytes per point further).
_MAX_POINTS_PER_BYTE = 1024 / 9


def _sh_signs(x: float, y: float, z: float) -> np.ndarray:
    """(15,) signs of the degree 1–3 SH coefficients under axis flips (x, y, z) = ±1, in the
    INRIA coefficient order (as the reference's ``flipSh``)."""
    return np.array([y, z, x, x * y, y * z, 1, x * z, 1, y, x * y * z, y, z, x, z, x], dtype=np.float64)


def _block_sizes(n: int, degree: int, version: int) -> List[int]:
    return [9 * n, n, 3 * n, 3 * n, (3 if version == 2 else 4) * n, 3 * _SH_DIM[degree] * n]


def _extensions(records: bytes, path: str) -> Dict[int, bytes]:
    """Extension type -> payload from back-to-back ``[u32 type][u32 length][payload]`` records."""
    found, offset = {}, 0
    while offset + 8 <= len(records):
        kind, length = struct.unpack_from("<II", records, offset)
        if offset + 8 + length > len(records):
            raise PairGSError("truncated SPZ extension record", path)
        found[kind] = records[offset + 8: offset + 8 + length]
        offset += 8 + length
    return found


def _gunzip(data: bytes, path: str) -> Tuple[dict, List[bytes], bytes]:
    """Header, attribute blocks and trailing extension bytes of a version 2–3 file."""
    inflater = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        head = inflater.decompress(data, 16)
        header = _header(head, len(data), path)
        if header["version"] not in (2, 3):
            raise PairGSError(f"SPZ version {header['version']} in a gzip stream is not supported "
                              "(versions 2 and 3 are gzip, 4 is zstd)", path)
        sizes = _block_sizes(header["n"], header["degree"], header["version"])
        body = inflater.decompress(inflater.unconsumed_tail, sum(sizes) + (1 << 20))
    except zlib.error as exc:
        raise PairGSError(f"corrupt gzip stream ({exc})", path) from None
    if len(body) < sum(sizes):
        raise PairGSError(f"truncated: {len(body)} bytes of splat data, expected {sum(sizes)}", path)
    blocks, offset = [], 0
    for size in sizes:
        blocks.append(body[offset: offset + size])
        offset += size
    return header, blocks, body[offset:] if header["flags"] & 2 else b""


def _header(head: bytes, file_size: int, path: str) -> dict:
    if len(head) < 16:
        raise PairGSError("truncated SPZ header", path)
    magic, version, n, degree, fractional, flags = struct.unpack_from("<IIIBBB", head)
    if magic != MAGIC:
        raise PairGSError("not an SPZ file (no NGSP magic)", path)
    if version not in (2, 3, 4):
        raise PairGSError(f"SPZ version {version} is not supported (versions 2–4 are)", path)
    if degree > 4:
        raise PairGSError(f"SPZ SH degree {degree} is not 0..4", path)
    if n == 0:
        raise PairGSError("zero splats", path)
    if n > file_size * _MAX_POINTS_PER_BYTE:
        raise PairGSError(f"header claims {n} splats, more than a {file_size}-byte file can hold", path)
    return {"version": version, "n": n, "degree": degree, "fractional": fractional, "flags": flags}


def _unzstd(data: bytes, path: str) -> Tuple[dict, List[bytes], bytes]:
    """Header, attribute blocks and extension bytes of a version 4 file."""
    import zstandard

    if len(data) < 32:
        raise PairGSError("truncated SPZ header", path)
    header = _header(data[:16], len(data), path)
    if header["version"] != 4:
        raise PairGSError(f"SPZ version {header['version']} with a plain header is not supported "
                          "(version 4 is)", path)
    n_streams, toc = struct.unpack_from("<BI", data, 15)
    sizes = [size for size in _block_sizes(header["n"], header["degree"], 4) if size]
    if n_streams != len(sizes):
        raise PairGSError(f"{n_streams} attribute streams, expected {len(sizes)}", path)
    if toc < 32 or toc + 16 * n_streams > len(data):
        raise PairGSError("SPZ table of contents lies outside the file (truncated?)", path)
    blocks, offset = [], toc + 16 * n_streams
    for index, expected in enumerate(sizes):
        compressed, uncompressed = struct.unpack_from("<QQ", data, toc + 16 * index)
        if uncompressed != expected:
            raise PairGSError(f"stream {index} holds {uncompressed} bytes, expected {expected}", path)
        if offset + compressed > len(data):
            raise PairGSError(f"truncated: stream {index} ends past the end of the file", path)
        chunk = data[offset: offset + compressed]
        offset += compressed
        try:
            declared = zstandard.frame_content_size(chunk)
            if declared not in (-1, expected):
                raise PairGSError(f"stream {index} declares {declared} bytes, expected {expected}", path)
            block = zstandard.ZstdDecompressor().decompress(chunk, max_output_size=expected)
        except zstandard.ZstdError as exc:
            raise PairGSError(f"corrupt zstd stream {index} ({exc})", path) from None
        if len(block) != expected:
            raise PairGSError(f"stream {index} inflates to {len(block)} bytes, expected {expected}", path)
        blocks.append(block)
    if offset != len(data):
        raise PairGSError(f"{len(data) - offset} bytes after the last stream", path)
    blocks += [b""] * (6 - len(blocks))  # a degree-0 file has no SH stream
    return header, blocks, data[32:toc] if header["flags"] & 2 else b""


def _fixed24(block: bytes, n: int, fractional: int) -> np.ndarray:
    raw = np.frombuffer(block, dtype=np.uint8).reshape(n, 3, 3).astype(np.int32)
    value = raw[..., 0] | (raw[..., 1] << 8) | (raw[..., 2] << 16)
    value = np.where(value & 0x800000, value - (1 << 24), value)
    return value / float(1 << fractional)


def _rotations(block: bytes, n: int, version: int) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z)."""
    if version == 2:
        xyz = np.frombuffer(block, dtype=np.uint8).reshape(n, 3) / 127.5 - 1.0
        w = np.sqrt(np.maximum(0.0, 1.0 - (xyz ** 2).sum(axis=1)))
        return np.concatenate([w[:, None], xyz], axis=1)
    packed = np.frombuffer(block, dtype="<u4").astype(np.int64)
    largest = packed >> 30
    xyzw = np.zeros((n, 4))
    remaining = packed.copy()
    for component in (3, 2, 1, 0):  # written largest-index first, so read back from the end
        rows = largest != component
        magnitude = (remaining & 511) / 511.0 * np.sqrt(0.5)
        value = np.where((remaining >> 9) & 1, -magnitude, magnitude)
        xyzw[rows, component] = value[rows]
        remaining = np.where(rows, remaining >> 10, remaining)
    rebuilt = np.sqrt(np.maximum(0.0, 1.0 - (xyzw ** 2).sum(axis=1)))
    xyzw[np.arange(n), largest] = rebuilt
    return xyzw[:, [3, 0, 1, 2]]


def _stored_axes(spz_axes: Optional[str], extensions: Dict[int, bytes], path: str) -> str:
    if spz_axes is not None:
        if spz_axes.upper() not in AXES[:8]:
            raise PairGSError(f"spz_axes {spz_axes!r} is not one of {', '.join(AXES[:8])}", path)
        return spz_axes.upper()
    payload = extensions.get(_COORDINATE_SYSTEM_EXTENSION)
    if payload is None or len(payload) < 4 or struct.unpack_from("<I", payload)[0] == 0:
        return "RUB"  # the format's default (the reference resolves UNSPECIFIED to it too)
    value = struct.unpack_from("<I", payload)[0]
    if not 1 <= value <= len(AXES):
        raise PairGSError(f"SPZ coordinate-system extension names unknown system {value}", path)
    if value > 8:
        raise PairGSError(f"SPZ stored in rotated axes {AXES[value - 1]} is not supported "
                          "(axes that only flip x, y or z are)", path)
    return AXES[value - 1]


def read_spz(path: PathLike, spz_axes: Optional[str] = None) -> GaussianScene:
    """Read a Niantic ``.spz`` (versions 2–4), SH degree kept up to 3.

    Parameters
    ----------
    spz_axes : str, optional
        The axes the file's coordinates are in, one of :data:`AXES`' first eight (e.g. ``"RUB"``);
        they are converted to the PLY's RDF. Default: the file's coordinate-system extension,
        else the format's RUB; ``"RDF"`` reads the coordinates unchanged.
    """
    path = os.fspath(path)
    data = read_bytes(path)
    if data[:4] == struct.pack("<I", MAGIC):
        header, blocks, extension_bytes = _unzstd(data, path)
    elif data[:2] == b"\x1f\x8b":
        header, blocks, extension_bytes = _gunzip(data, path)
    else:
        raise PairGSError("not an SPZ file (neither NGSP nor gzip)", path)
    n, degree, version = header["n"], header["degree"], header["version"]
    extensions = _extensions(extension_bytes, path)

    means = _fixed24(blocks[0], n, header["fractional"])
    logits = opacity_logits(np.frombuffer(blocks[1], dtype=np.uint8) / 255.0)
    f_dc = (np.frombuffer(blocks[2], dtype=np.uint8).reshape(n, 3) / 255.0 - 0.5) / COLOR_SCALE
    log_scales = np.frombuffer(blocks[3], dtype=np.uint8).reshape(n, 3) / 16.0 - 10.0
    quats = _rotations(blocks[4], n, version)
    rest = (np.frombuffer(blocks[5], dtype=np.uint8).reshape(n, _SH_DIM[degree], 3) - 128.0) / 128.0
    if degree == 4:
        warnings.warn(f"{path}: dropped SH band 4 (9 coefficients per channel) of {n} splats; "
                      "SH degree 3 is kept", stacklevel=2)
        rest = rest[:, : _SH_DIM[3]]

    axes = _stored_axes(spz_axes, extensions, path)
    if axes != "RDF":
        flips = np.array([1.0 if a == b else -1.0 for a, b in zip(axes, "RDF")])
        means = means * flips
        quats = quats * np.array([1.0, flips[1] * flips[2], flips[0] * flips[2], flips[0] * flips[1]])
        rest = rest * _sh_signs(*flips)[: rest.shape[1], None]
    sh = np.concatenate([f_dc[:, None, :], rest], axis=1)
    return scene_from_parameters(path, means, quats, log_scales, logits, sh)
