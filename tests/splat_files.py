"""Writers of small .splat and .spz files for tests, from the formats' specifications (the
antimatter15 viewer's 32-byte records; the nianticlabs/spz README and packer), written
independently of the readers under test."""

import gzip
import math
import struct

import numpy as np
import zstandard

SH_C0 = 0.28209479177387814


def write_splat(scene, path):
    """A .splat as antimatter15's convert.py makes one: colours and opacity truncated to bytes."""
    n = len(scene)
    records = np.zeros(n, dtype=[("p", "<f4", 3), ("s", "<f4", 3), ("c", "u1", 4), ("r", "u1", 4)])
    records["p"] = scene.means
    records["s"] = np.exp(scene.log_scales)
    rgba = np.concatenate([SH_C0 * scene.sh[:, 0] + 0.5, scene.opacities[:, None]], axis=1)
    records["c"] = np.clip(rgba * 255, 0, 255).astype(np.uint8)
    records["r"] = np.clip(scene.quats * 128 + 128, 0, 255).astype(np.uint8)
    path.write_bytes(records.tobytes())


def _to_u8(values):
    return np.clip(np.round(values), 0, 255).astype(np.uint8)


def _smallest_three(quats_wxyz):
    """uint32 per quaternion, packed as the spz library does (xyzw order, 9-bit magnitudes)."""
    out = []
    for w, x, y, z in quats_wxyz / np.linalg.norm(quats_wxyz, axis=1, keepdims=True):
        q = [x, y, z, w]
        largest = int(np.argmax(np.abs(q)))
        negate = q[largest] < 0
        comp = largest
        for i in range(4):
            if i != largest:
                negbit = int((q[i] < 0) ^ negate)
                mag = int(511 * (abs(q[i]) / math.sqrt(0.5)) + 0.5)
                comp = (comp << 10) | (negbit << 9) | mag
        out.append(comp)
    return np.array(out, dtype="<u4").tobytes()


def spz_blocks(scene, version, axes_flip=(1, -1, -1), degree=None, fractional=12):
    """The six attribute blocks of an spz file for ``scene`` (positions flipped into the stored
    axes by ``axes_flip``; RUB by default, as the format specifies)."""
    fx, fy, fz = axes_flip
    flip = np.array(axes_flip, dtype=np.float64)
    degree = scene.sh_degree if degree is None else degree
    means = np.round(scene.means * flip * (1 << fractional)).astype(np.int64) & 0xFFFFFF
    positions = np.stack([means & 255, (means >> 8) & 255, (means >> 16) & 255], axis=-1).astype(np.uint8)
    quats = scene.quats * np.array([1, fy * fz, fx * fz, fx * fy])
    if version == 2:
        q = quats / np.linalg.norm(quats, axis=1, keepdims=True)
        q = q * np.where(q[:, :1] < 0, -1.0, 1.0)
        rotations = _to_u8(q[:, 1:] * 127.5 + 127.5).tobytes()
    else:
        rotations = _smallest_three(quats)
    signs = np.array([fy, fz, fx, fx * fy, fy * fz, 1, fx * fz, 1, fy, fx * fy * fz, fy, fz, fx, fz, fx])
    rest = scene.sh[:, 1:] * signs[: scene.sh.shape[1] - 1, None]
    if degree == 4:  # pad a fourth band of zeros (stored as 128)
        rest = np.concatenate([rest, np.zeros((len(scene), 9, 3))], axis=1)
    return [positions.tobytes(), _to_u8(scene.opacities * 255).tobytes(),
            _to_u8(scene.sh[:, 0] * 0.15 * 255 + 127.5).tobytes(),
            _to_u8((scene.log_scales + 10) * 16).tobytes(), rotations,
            _to_u8(rest * 128 + 128).tobytes()]


def write_spz(scene, path, version=4, extensions=b"", degree=None, **blocks_options):
    """A .spz file: versions 2-3 one gzip stream, version 4 header + TOC + zstd streams.
    ``extensions`` are raw extension records (type, length, payload) to embed."""
    degree = scene.sh_degree if degree is None else degree
    blocks = spz_blocks(scene, version, degree=degree, **blocks_options)
    flags = 2 if extensions else 0
    header = struct.pack("<IIIBBBB", 0x5053474E, version, len(scene), degree, 12, flags, 0)
    if version < 4:
        path.write_bytes(gzip.compress(header + b"".join(blocks) + extensions))
        return
    streams = [zstandard.ZstdCompressor().compress(block) for block in blocks if block]
    header = struct.pack("<IIIBBBBI12x", 0x5053474E, version, len(scene), degree, 12, flags, len(streams),
                         32 + len(extensions))
    toc = b"".join(struct.pack("<QQ", len(s), len(b)) for s, b in zip(streams, [b for b in blocks if b]))
    path.write_bytes(header + extensions + toc + b"".join(streams))


def coordinate_extension(value):
    """An SPZ_ADOBE_coordinate_system extension record naming coordinate system ``value``."""
    return struct.pack("<III", 0xADBE0003, 4, value)
