"""Gaussian scenes (the type every stage works on) and INRIA 3DGS PLY files.

``GaussianScene`` keeps the parameters the way 3DGS optimises and stores them (log scales,
opacity logits, SH coefficients), so that a PLY read and written again is bit-exact; the
activated values (``scales``, ``opacities``, ``colors``) are derived on first access.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Optional, Sequence, Tuple

import numpy as np

from ..errors import PairGSError, PathLike
from .atomic import atomic_path

#: Zeroth-order real spherical harmonic; colour = SH_C0 · f_dc + 0.5 (INRIA 3DGS convention).
SH_C0 = 0.28209479177387814

#: |log σ| beyond which scales are clipped when activated: trained splats lie far inside
#: (σ ≈ e^-12 .. e^3 scene units), and the projected covariance of σ = e^20 is already ~1e31 px²,
#: so larger values (a log-scale of 100) would overflow float32 into inf.
LOG_SCALE_LIMIT = 20.0

_REQUIRED = ("x", "y", "z", "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3")
_DC = ("f_dc_0", "f_dc_1", "f_dc_2")
_RGB = ("red", "green", "blue")  # nerfstudio's export in its "rgb" colour mode
_NORMALS = ("nx", "ny", "nz")


def logit(p) -> np.ndarray:
    """log(p / (1 − p)): the stored form of an opacity p in [0, 1] (±inf at the ends)."""
    p = np.asarray(p, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.log(p) - np.log1p(-p)


def sh_degree_from_coeffs(n_coeffs: int) -> int:
    """SH degree d for (d+1)² coefficients per channel; ValueError for other counts."""
    degree = int(round(math.sqrt(n_coeffs))) - 1
    if degree < 0 or degree > 3 or (degree + 1) ** 2 != n_coeffs:
        raise ValueError(f"{n_coeffs} SH coefficients per channel is not (d+1)^2 for d in 0..3")
    return degree


def _normalise_quats(quats: np.ndarray) -> np.ndarray:
    """Unit quaternions; rows already unit to float32 precision are kept bit-exact."""
    norm = np.linalg.norm(quats.astype(np.float64), axis=1, keepdims=True)
    unit = np.abs(norm - 1.0) <= 2e-7
    out = np.where(unit, quats, quats / np.where(norm > 0, norm, 1.0))
    return out.astype(np.float32)


def quat_matrices(quats: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of unit quaternions (N, 4) in (w, x, y, z) order."""
    # scipy only when asked: reading a scene does not need it
    from scipy.spatial.transform import Rotation

    quats = np.asarray(quats, np.float64).reshape(-1, 4)
    return Rotation.from_quat(quats[:, [1, 2, 3, 0]]).as_matrix().reshape(-1, 3, 3)


@dataclass(frozen=True, eq=False)
class GaussianScene:
    """N anisotropic 3D Gaussians.

    Attributes
    ----------
    means : (N, 3) float32
        Centres in scene coordinates.
    quats : (N, 4) float32
        Rotations as unit quaternions (w, x, y, z).
    log_scales : (N, 3) float32
        Natural log of the standard deviations along the rotated axes (the PLY's ``scale_*``).
    opacity_logits : (N,) float32
        Logit of the opacity (the PLY's ``opacity``).
    sh : (N, (d+1)², 3) float32
        Spherical-harmonic colour coefficients, degree d in 0..3; ``sh[:, 0]`` is the DC term.
    normals : (N, 3) float32 or None
        The PLY's ``nx, ny, nz`` when it had them (3DGS writes zeros); kept for round trips.
    """

    means: np.ndarray
    quats: np.ndarray
    log_scales: np.ndarray
    opacity_logits: np.ndarray
    sh: np.ndarray
    normals: Optional[np.ndarray] = field(default=None)

    def __post_init__(self):
        n = self.means.shape[0] if self.means.ndim == 2 else -1
        expected = {"means": (n, 3), "quats": (n, 4), "log_scales": (n, 3), "opacity_logits": (n,)}
        for name, shape in expected.items():
            value = np.ascontiguousarray(getattr(self, name), dtype=np.float32)
            if value.shape != shape:
                raise PairGSError(f"{name} has shape {value.shape}, expected {shape}")
            object.__setattr__(self, name, value)
        sh = np.ascontiguousarray(self.sh, dtype=np.float32)
        if sh.ndim != 3 or sh.shape[0] != n or sh.shape[2] != 3:
            raise PairGSError(f"sh has shape {sh.shape}, expected ({n}, (d+1)^2, 3)")
        try:
            sh_degree_from_coeffs(sh.shape[1])
        except ValueError as exc:
            raise PairGSError(f"sh: {exc}") from None
        object.__setattr__(self, "sh", sh)
        if self.normals is not None:
            normals = np.ascontiguousarray(self.normals, dtype=np.float32)
            if normals.shape != (n, 3):
                raise PairGSError(f"normals has shape {normals.shape}, expected ({n}, 3)")
            object.__setattr__(self, "normals", normals)

    @classmethod
    def from_arrays(cls, means, quats, scales, opacities, colors) -> "GaussianScene":
        """A degree-0 scene from activated values.

        Parameters
        ----------
        means : (N, 3) array_like
        quats : (N, 4) array_like
            (w, x, y, z), normalised here; a zero quaternion is an error.
        scales : (N, 3) array_like
            Linear standard deviations, > 0.
        opacities : (N,) array_like
            In [0, 1].
        colors : (N, 3) array_like
            RGB in [0, 1], stored as the SH DC term.
        """
        means = np.asarray(means, dtype=np.float64)
        quats = np.asarray(quats, dtype=np.float64)
        scales = np.asarray(scales, dtype=np.float64)
        opacities = np.asarray(opacities, dtype=np.float64)
        colors = np.asarray(colors, dtype=np.float64)
        if quats.ndim == 2 and np.any(np.linalg.norm(quats, axis=1) == 0):
            raise PairGSError("quats: zero-norm quaternion")
        if np.any(scales <= 0):
            raise PairGSError("scales must be > 0")
        if np.any((opacities < 0) | (opacities > 1)):
            raise PairGSError("opacities must lie in [0, 1]")
        return cls(
            means=means,
            quats=quats / np.linalg.norm(quats, axis=-1, keepdims=True) if quats.ndim == 2 else quats,
            log_scales=np.log(scales),
            opacity_logits=logit(opacities),
            sh=((colors - 0.5) / SH_C0).reshape(-1, 1, 3) if colors.ndim == 2 else colors,
        )

    def __len__(self) -> int:
        return int(self.means.shape[0])

    @property
    def sh_degree(self) -> int:
        return sh_degree_from_coeffs(self.sh.shape[1])

    @cached_property
    def scales(self) -> np.ndarray:
        """(N, 3) float32 linear standard deviations, log-scales clipped to ±LOG_SCALE_LIMIT
        (with a warning counting the Gaussians clipped; ``log_scales`` keep the stored values)."""
        log = self.log_scales.astype(np.float64)
        beyond = int((np.abs(log) > LOG_SCALE_LIMIT).any(axis=1).sum())
        if beyond:
            warnings.warn(f"{beyond} of {len(self)} Gaussians have a log-scale beyond ±{LOG_SCALE_LIMIT:g}; "
                          f"clipped to ±{LOG_SCALE_LIMIT:g} where used", stacklevel=2)
        return np.exp(np.clip(log, -LOG_SCALE_LIMIT, LOG_SCALE_LIMIT)).astype(np.float32)

    @cached_property
    def opacities(self) -> np.ndarray:
        """(N,) float32 opacities in [0, 1]."""
        return (0.5 + 0.5 * np.tanh(0.5 * self.opacity_logits.astype(np.float64))).astype(np.float32)

    @cached_property
    def colors(self) -> np.ndarray:
        """(N, 3) float32 RGB in [0, 1] from the degree-0 SH term (view-independent colour)."""
        return np.clip(SH_C0 * self.sh[:, 0, :] + 0.5, 0.0, 1.0).astype(np.float32)

    def subset(self, index) -> "GaussianScene":
        """The Gaussians selected by an index array or boolean mask, in that order."""
        return GaussianScene(
            means=self.means[index], quats=self.quats[index], log_scales=self.log_scales[index],
            opacity_logits=self.opacity_logits[index], sh=self.sh[index],
            normals=None if self.normals is None else self.normals[index])

    def bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(min, max) corners of the centres, each (3,); zeros for an empty scene."""
        if len(self) == 0:
            return np.zeros(3), np.zeros(3)
        return self.means.min(axis=0), self.means.max(axis=0)


# --------------------------------------------------------------------------- PLY I/O


def _float_columns(data: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """(N, len(names)) float32 columns of a structured vertex array.

    When every property is float32 the record array is viewed as an (N, P) matrix without a
    copy, so a few million Gaussians cost one gather instead of a Python loop over fields.
    """
    all_names = data.dtype.names
    if all(data.dtype[name] == np.dtype("<f4") for name in all_names) and data.dtype.itemsize == 4 * len(all_names):
        matrix = np.ascontiguousarray(data).view("<f4").reshape(len(data), len(all_names))
        return matrix[:, [all_names.index(name) for name in names]].astype(np.float32, copy=False)
    return np.stack([np.asarray(data[name], dtype=np.float32) for name in names], axis=1)


def scene_from_parameters(path: PathLike, means, quats, log_scales, opacity_logits, sh,
                          normals=None) -> GaussianScene:
    """A scene from stored parameters decoded from ``path``, dropping unusable Gaussians.

    Gaussians with NaN/inf in their means, scales or quaternions, a NaN opacity logit or a
    zero-norm quaternion are dropped with one warning that counts them; a file where none
    remain is refused. Quaternions are normalised (rows already unit are kept bit-exact).

    Parameters
    ----------
    means : (N, 3)
    quats : (N, 4)
        (w, x, y, z), any norm.
    log_scales : (N, 3)
    opacity_logits : (N,)
    sh : (N, (d+1)², 3)
    normals : (N, 3) or None
    """
    means, quats, log_scales = (np.asarray(a, dtype=np.float32) for a in (means, quats, log_scales))
    logits, sh = np.asarray(opacity_logits, dtype=np.float32), np.asarray(sh, dtype=np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~(np.isfinite(means).all(1) & np.isfinite(quats).all(1) & np.isfinite(log_scales).all(1)
                & ~np.isnan(logits) & (np.abs(quats).sum(1) > 0))
    n_bad = int(bad.sum())
    if n_bad:
        if n_bad == len(means):
            raise PairGSError(f"all {n_bad} Gaussians have NaN/inf means, scales or quaternions "
                              "or zero-norm quaternions", path)
        warnings.warn(f"{os.fspath(path)}: dropped {n_bad} of {len(means)} Gaussians with NaN/inf means, "
                      "scales or quaternions or zero-norm quaternions", stacklevel=3)
        keep = ~bad
        means, quats, log_scales, logits, sh = means[keep], quats[keep], log_scales[keep], logits[keep], sh[keep]
        normals = normals[keep] if normals is not None else None
    return GaussianScene(means=means, quats=_normalise_quats(quats), log_scales=log_scales,
                         opacity_logits=logits, sh=sh, normals=normals)


def _not_inria(path: str, default: str) -> str:
    """The error for a PLY without the INRIA properties: what it is instead, when another
    format of the registry reads it."""
    from .formats import registry

    try:
        kind = registry.find_format(path)
    except PairGSError:
        return default
    if kind is None or kind in ("ply", "nerfstudio-ply"):  # the registry's layouts read_ply reads
        return default
    return f"is a {registry.splat_format(kind).label}, not an INRIA 3DGS PLY: read it with read_gaussians"


def read_ply_data(path: PathLike):
    """A ``plyfile.PlyData`` of ``path``; one-line PairGSError for a missing or unreadable PLY."""
    from plyfile import PlyData, PlyElementParseError, PlyHeaderParseError

    try:
        return PlyData.read(os.fspath(path))
    except FileNotFoundError:
        raise PairGSError("no such file", path) from None
    except (PlyHeaderParseError, PlyElementParseError, ValueError, OSError, EOFError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise PairGSError(f"not a readable PLY file ({reason})", path) from None


def read_ply(path: PathLike) -> GaussianScene:
    """Read an INRIA 3DGS PLY (binary or ASCII; with or without normals; SH degree 0–3).

    nerfstudio's export with ``red, green, blue`` (uchar 0–255 or float 0–1) instead of
    ``f_dc_*`` is read too: the colour becomes the SH DC term, ``(rgb - 0.5) / SH_C0``.
    Gaussians with NaN/inf values are dropped with a counted warning
    (:func:`scene_from_parameters`). A PLY of 0 vertices (an empty selection that
    ``pairgs query --out`` wrote) reads as a scene of 0 Gaussians, as :func:`write_ply` writes
    one; a build refuses such a scene. Other splat layouts are read by
    :func:`pairgs_ros.io.gaussians.read_gaussians`; given one, this names it.
    """
    path = os.fspath(path)
    ply = read_ply_data(path)
    element_names = [element.name for element in ply.elements]
    if "vertex" not in element_names:
        raise PairGSError(_not_inria(path, "no 'vertex' element"), path)
    vertex = ply["vertex"]
    names = [prop.name for prop in vertex.properties]
    rgb = "f_dc_0" not in names and all(c in names for c in _RGB)
    colour = _RGB if rgb else _DC
    missing = [name for name in _REQUIRED + colour if name not in names]
    if {"x", "y", "z"} <= set(names) and not {"opacity", "scale_0", "rot_0"} & set(names):
        raise PairGSError("is a plain point cloud (x, y, z" + (", colour" if rgb else "") + "), not Gaussians: no "
                          "opacity, scale_* or rot_* properties; give the trained 3DGS splat file", path)
    if missing:
        raise PairGSError(_not_inria(path, f"missing required vertex properties: {', '.join(missing)}"), path)
    rest = sorted((name for name in names if name.startswith("f_rest_")), key=lambda s: int(s[7:]))
    if rest != [f"f_rest_{i}" for i in range(len(rest))] or len(rest) % 3:
        raise PairGSError(f"f_rest_* properties are not f_rest_0..f_rest_{{3K-1}} ({len(rest)} found)", path)
    try:
        degree = sh_degree_from_coeffs(len(rest) // 3 + 1)
    except ValueError:
        raise PairGSError(f"{len(rest)} f_rest_* properties do not match SH degree 0..3", path) from None
    has_normals = all(name in names for name in _NORMALS)
    columns = list(colour + _REQUIRED) + (list(_NORMALS) if has_normals else []) + rest
    try:
        values = _float_columns(vertex.data, columns)
    except (ValueError, OSError) as exc:
        raise PairGSError(f"not a readable PLY file ({exc})", path) from None

    f_dc, means, logits = values[:, 0:3], values[:, 3:6], values[:, 6]
    if rgb:  # nerfstudio writes uchar 0..255 (its float variant is already 0..1)
        integral = vertex.data.dtype["red"].kind in "ui"
        f_dc = ((f_dc / 255.0 if integral else f_dc) - 0.5) / SH_C0
    log_scales, quats = values[:, 7:10], values[:, 10:14]
    normals = values[:, 14:17] if has_normals else None
    k_rest = (degree + 1) ** 2 - 1
    sh = np.empty((len(values), k_rest + 1, 3), dtype=np.float32)
    sh[:, 0, :] = f_dc
    if k_rest:  # f_rest is channel-major: all coefficients of R, then G, then B.
        sh[:, 1:, :] = values[:, len(columns) - 3 * k_rest:].reshape(-1, 3, k_rest).transpose(0, 2, 1)
    return scene_from_parameters(path, means, quats, log_scales, logits, sh, normals)


def write_ply(scene: GaussianScene, path: PathLike, normals: bool = True) -> None:
    """Write ``scene`` as a binary little-endian INRIA 3DGS PLY, atomically (temp file + rename).

    ``normals`` writes ``nx, ny, nz`` (the scene's, or zeros as 3DGS does).
    """
    from plyfile import PlyData, PlyElement

    n, k = len(scene), scene.sh.shape[1]
    names = ["x", "y", "z"] + (list(_NORMALS) if normals else []) + ["f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(3 * (k - 1))]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    parts = [scene.means]
    if normals:
        parts.append(scene.normals if scene.normals is not None else np.zeros((n, 3), np.float32))
    parts += [scene.sh[:, 0, :], scene.sh[:, 1:, :].transpose(0, 2, 1).reshape(n, 3 * (k - 1)),
              scene.opacity_logits[:, None], scene.log_scales, scene.quats]
    matrix = np.ascontiguousarray(np.concatenate(parts, axis=1), dtype="<f4")
    records = matrix.view([(name, "<f4") for name in names]).reshape(n)
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(records, "vertex")], byte_order="<").write(tmp)
