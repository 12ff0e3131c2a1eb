"""The compositing contract shared by every back end (INRIA 3DGS reference rasterizer).

Written once here and used by the numba and the torch back ends:

- camera-space depth z = (W·μ + t)_z; a Gaussian with z ≤ ``near`` is culled;
- 2D covariance Σ' = J·W·Σ·Wᵀ·Jᵀ + 0.3·I with the INRIA Jacobian (x/z and y/z clamped to
  1.3 × the half field of view, as the reference does), Σ = R·S·Sᵀ·Rᵀ;
- continuous image position u = fx·x/z + cx, v = fy·y/z + cy; pixel (x, y) is sampled at
  (x + 0.5, y + 0.5);
- footprint: the pixels whose centre lies within ``radius = ceil(3·√λ_max(Σ'))`` of (u, v) in
  x and in y (a square box), where λ_max = mid + √max(0.1, mid² − det), cut on each axis to
  ``ceil(√(2·ln(255·o) + margin)·√Σ'_xx)`` in x (``Σ'_yy`` in y), the box of the ellipse
  where α = o·exp(−q/2) can reach 1/255 (q ≤ 2·ln(255·o)). Outside it every α is below 1/255
  and skipped, so the cut changes no result, only the pixels read; faint or elongated Gaussians
  get a much smaller box (opaque round ones keep theirs: 3.3 σ > 3 σ);
- α = min(0.99, o·exp(−½ dᵀΣ'⁻¹d)), d = pixel centre − (u, v); an α < 1/255 is skipped; a
  positive exponent (numerically impossible but guarded in the reference) is skipped too;
- front to back by z (ties by index); weight w = α·T with T the transmittance before the
  Gaussian; a pixel stops *before* the Gaussian that would take T below 1e-4.

The projection is written twice in this module, side by side, because no single form runs well
on both back ends: vectorised torch (:func:`project`, any device) and a per-Gaussian numba loop
(:func:`project_cpu`, ~10× faster on the CPU than torch's elementwise ops). The tests hold both
to an independent float64 reference and to each other.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional

import numba
import numpy as np
import torch

from ..errors import PairGSError
from ..io.cameras.camera import Camera
from ..io.scene import GaussianScene

ALPHA_MAX = 0.99
ALPHA_MIN = 1.0 / 255.0
T_MIN = 1e-4
COV2D_BLUR = 0.3
SIGMA_EXTENT = 3.0
#: added to the squared Mahalanobis radius where α = 1/255: float32 rounding of the exponent
#: (large for elongated footprints) must never leave a pixel the compositing keeps out of the box
ALPHA_EXTENT_MARGIN = 0.2
DEFAULT_NEAR = 0.01
FRUSTUM_CLAMP = 1.3

#: Per-Gaussian mask codes of docs/method.md (IN) (valid mask ids are >= 0).
NOISE = -1
INVISIBLE = -2
#: ω_iv below this is "invisible in v".
VISIBLE_EPS = 1e-4


@dataclass(frozen=True)
class PreparedScene:
    """View-independent tensors of a scene on one device.

    Attributes
    ----------
    means : (N, 3) float32
    cov3d : (N, 6) float32
        World-space covariance R·S·Sᵀ·Rᵀ as its upper triangle (xx, xy, xz, yy, yz, zz).
    opacities : (N,) float32
    colors : (N, 3) float32
        Degree-0 RGB in [0, 1].
    """

    means: torch.Tensor
    cov3d: torch.Tensor
    opacities: torch.Tensor
    colors: torch.Tensor

    @property
    def device(self) -> torch.device:
        return self.means.device

    def __len__(self) -> int:
        return int(self.means.shape[0])

    @functools.cached_property
    def alpha_reach(self) -> np.ndarray:
        """(N,) float32: √(2·ln(max(1, 255·o)) + ALPHA_EXTENT_MARGIN), in standard deviations, how
        far from its centre a Gaussian's α can reach 1/255. It depends on the opacity alone, so
        the CPU projection reads it instead of taking a logarithm per Gaussian and view (a fifth
        of the projection's time at 1 M Gaussians)."""
        out = np.empty(len(self), np.float32)
        _alpha_reach(np.ascontiguousarray(self.opacities.detach().cpu().numpy(), np.float32), out)
        return out

    @classmethod
    def from_scene(cls, scene: GaussianScene, device="cpu") -> "PreparedScene":
        q = torch.as_tensor(scene.quats, dtype=torch.float64)
        w, x, y, z = q.unbind(1)
        rotation = torch.stack([
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], dim=1).reshape(-1, 3, 3)
        m = rotation * torch.as_tensor(scene.scales, dtype=torch.float64)[:, None, :]
        full = m @ m.transpose(1, 2)
        cov3d = full[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
        as32 = dict(dtype=torch.float32, device=device)
        return cls(means=torch.as_tensor(scene.means, **as32), cov3d=cov3d.to(**as32),
                   opacities=torch.as_tensor(scene.opacities, **as32),
                   colors=torch.as_tensor(scene.colors, **as32))

    def subset(self, index: torch.Tensor) -> "PreparedScene":
        return PreparedScene(self.means[index], self.cov3d[index], self.opacities[index], self.colors[index])


@dataclass(frozen=True)
class Projected:
    """Per-Gaussian screen-space quantities for one view (all tensors on the scene's device).

    Attributes
    ----------
    xy : (N, 2) float32
        Continuous image position (u, v); pixel centres are at integer + 0.5.
    conic : (N, 3) float32
        Inverse 2D covariance (a, b, c) of [[a, b], [b, c]].
    depth : (N,) float32
        Camera-space z.
    radius : (N,) int32
        Half-width in pixels of the square 3 σ box; 0 for a culled Gaussian.
    extent : (N, 2) int32
        Half-widths in x and y of the footprint box: ``radius`` cut to where α can reach 1/255.
    opacity : (N,) float32
    center_px : (N,) int64
        Flat index y·W + x of the pixel holding the projected centre, −1 when z ≤ near or the
        centre is outside the image.
    """

    xy: torch.Tensor
    conic: torch.Tensor
    depth: torch.Tensor
    radius: torch.Tensor
    extent: torch.Tensor
    opacity: torch.Tensor
    center_px: torch.Tensor


@dataclass(frozen=True)
class CompositeResult:
    """One composited view, as both back ends return it (numpy arrays on the host).

    Attributes
    ----------
    weight : (N,) float32
        ω_iv = Σ_p α_ip·T_ip per Gaussian.
    center_px : (N,) int64
        Flat index y·W + x of the projected centre; −1 behind the near plane or outside.
    max_px : (N,) int64
        Flat index of the pixel of largest weight (lowest index on ties); −1 for none.
    id_map : (H, W) int64
        Per pixel the Gaussian of largest weight (the front-most on ties); −1 where none.
    alpha : (H, W) float32
        Accumulated opacity 1 − T.
    rgb : (H, W, 3) float32 or None
        Σ w·colour, when colours were given.
    feature_sum : (N, D) float32 or None
        Σ_p w_ip·F(p) over the pixels that have a feature, when pixel features were given.
    feature_weight : (N,) float32 or None
        Σ_p w_ip over those pixels.
    evaluations : int
        Splat-pixel evaluations: footprint pixels reached before their pixel stopped.
    footprint_pairs : int
        Every (Gaussian, pixel) pair of the clipped footprint boxes, stopped or not.
    """

    weight: np.ndarray
    center_px: np.ndarray
    max_px: np.ndarray
    id_map: np.ndarray
    alpha: np.ndarray
    rgb: Optional[np.ndarray]
    feature_sum: Optional[np.ndarray]
    feature_weight: Optional[np.ndarray]
    evaluations: int
    footprint_pairs: int


def check_camera(camera: Camera) -> None:
    """Cameras are validated on construction; this guards objects built around that check."""
    if not isinstance(camera, Camera):
        raise PairGSError(f"expected a Camera, got {type(camera).__name__}")


def project(prepared: PreparedScene, camera: Camera, near: float = DEFAULT_NEAR) -> Projected:
    """Project every Gaussian of ``prepared`` into ``camera`` following the contract above."""
    check_camera(camera)
    if not near > 0:
        raise PairGSError(f"near plane must be > 0, got {near}")
    device = prepared.device
    rot = torch.as_tensor(camera.rotation, dtype=torch.float32, device=device)
    translation = torch.as_tensor(camera.translation, dtype=torch.float32, device=device)
    p = prepared.means @ rot.T + translation
    z = p[:, 2]
    in_front = z > near
    zs = torch.where(in_front, z, torch.ones_like(z))
    inv_z = 1.0 / zs
    lim_x = FRUSTUM_CLAMP * 0.5 * camera.width / camera.fx
    lim_y = FRUSTUM_CLAMP * 0.5 * camera.height / camera.fy
    x_over_z = torch.clamp(p[:, 0] * inv_z, -lim_x, lim_x)
    y_over_z = torch.clamp(p[:, 1] * inv_z, -lim_y, lim_y)
    # T = J·W row by row (J = [[fx/z, 0, -fx·x/z²], [0, fy/z, -fy·y/z²]]), written out per
    # element: batched 2×3 matmuls are several times slower on the CPU.
    j00, j02 = camera.fx * inv_z, -camera.fx * x_over_z * inv_z
    j11, j12 = camera.fy * inv_z, -camera.fy * y_over_z * inv_z
    t0 = j00[:, None] * rot[0] + j02[:, None] * rot[2]  # (N, 3)
    t1 = j11[:, None] * rot[1] + j12[:, None] * rot[2]
    xx, xy_, xz, yy, yz, zz = prepared.cov3d.unbind(1)

    def sigma_times(t):
        return torch.stack([xx * t[:, 0] + xy_ * t[:, 1] + xz * t[:, 2],
                            xy_ * t[:, 0] + yy * t[:, 1] + yz * t[:, 2],
                            xz * t[:, 0] + yz * t[:, 1] + zz * t[:, 2]], dim=1)

    s0, s1 = sigma_times(t0), sigma_times(t1)
    a = (t0 * s0).sum(1) + COV2D_BLUR
    b = (t0 * s1).sum(1)
    c = (t1 * s1).sum(1) + COV2D_BLUR
    det = a * c - b * b
    ok = in_front & (det > 0)
    inv_det = torch.where(ok, 1.0 / torch.where(ok, det, torch.ones_like(det)), torch.zeros_like(det))
    conic = torch.stack([c * inv_det, -b * inv_det, a * inv_det], dim=1)
    mid = 0.5 * (a + c)
    lambda_max = mid + torch.sqrt(torch.clamp(mid * mid - det, min=0.1))
    radius = torch.ceil(SIGMA_EXTENT * torch.sqrt(lambda_max)).to(torch.int32)
    radius = torch.where(ok, radius, torch.zeros_like(radius))
    reach = torch.sqrt(2.0 * torch.log(torch.clamp(255.0 * prepared.opacities, min=1.0)) + ALPHA_EXTENT_MARGIN)
    extent = torch.minimum(radius[:, None], torch.ceil(reach[:, None] * torch.sqrt(torch.stack([a, c], 1))
                                                       ).to(torch.int32))
    u = camera.fx * p[:, 0] * inv_z + camera.cx
    v = camera.fy * p[:, 1] * inv_z + camera.cy
    inside = in_front & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    ui = torch.clamp(torch.floor(u), 0, camera.width - 1).to(torch.int64)
    vi = torch.clamp(torch.floor(v), 0, camera.height - 1).to(torch.int64)
    center_px = torch.where(inside, vi * camera.width + ui, torch.full_like(ui, -1))
    opacity = torch.where(ok, prepared.opacities, torch.zeros_like(prepared.opacities))
    return Projected(xy=torch.stack([u, v], dim=1), conic=conic, depth=z, radius=radius, extent=extent,
                     opacity=opacity, center_px=center_px)


@numba.njit(parallel=True, cache=True)
def _alpha_reach(opacities, out):
    for i in numba.prange(opacities.shape[0]):
        out[i] = np.sqrt(np.float32(2.0) * np.log(max(np.float32(1.0), np.float32(255.0) * opacities[i]))
                         + np.float32(ALPHA_EXTENT_MARGIN))


@numba.njit(parallel=True, cache=True)
def _project_kernel(means, cov3d, opacities, alpha_reach, rot, trans, fx, fy, cx, cy, width, height, near, lim_x, lim_y,
                    splat, bounds, center_px, depth):
    f32 = np.float32
    for i in numba.prange(means.shape[0]):
        mx, my, mz = means[i, 0], means[i, 1], means[i, 2]
        px = rot[0, 0] * mx + rot[0, 1] * my + rot[0, 2] * mz + trans[0]
        py = rot[1, 0] * mx + rot[1, 1] * my + rot[1, 2] * mz + trans[1]
        pz = rot[2, 0] * mx + rot[2, 1] * my + rot[2, 2] * mz + trans[2]
        depth[i] = pz
        center_px[i] = -1
        bounds[i, 0], bounds[i, 1], bounds[i, 2], bounds[i, 3] = 0, -1, 0, -1
        splat[i, 5] = f32(0.0)
        if not pz > near:
            continue
        inv_z = f32(1.0) / pz
        u = fx * px * inv_z + cx
        v = fy * py * inv_z + cy
        if u >= 0 and u < width and v >= 0 and v < height:
            center_px[i] = np.int64(np.floor(v)) * width + np.int64(np.floor(u))
        xz = min(max(px * inv_z, -lim_x), lim_x)
        yz = min(max(py * inv_z, -lim_y), lim_y)
        j00, j02 = fx * inv_z, -fx * xz * inv_z
        j11, j12 = fy * inv_z, -fy * yz * inv_z
        t00 = j00 * rot[0, 0] + j02 * rot[2, 0]
        t01 = j00 * rot[0, 1] + j02 * rot[2, 1]
        t02 = j00 * rot[0, 2] + j02 * rot[2, 2]
        t10 = j11 * rot[1, 0] + j12 * rot[2, 0]
        t11 = j11 * rot[1, 1] + j12 * rot[2, 1]
        t12 = j11 * rot[1, 2] + j12 * rot[2, 2]
        sxx, sxy, sxz, syy, syz, szz = (cov3d[i, 0], cov3d[i, 1], cov3d[i, 2], cov3d[i, 3], cov3d[i, 4],
                                        cov3d[i, 5])
        s10 = sxx * t10 + sxy * t11 + sxz * t12
        s11 = sxy * t10 + syy * t11 + syz * t12
        s12 = sxz * t10 + syz * t11 + szz * t12
        a = t00 * (sxx * t00 + sxy * t01 + sxz * t02) + t01 * (sxy * t00 + syy * t01 + syz * t02) \
            + t02 * (sxz * t00 + syz * t01 + szz * t02) + f32(COV2D_BLUR)
        b = t00 * s10 + t01 * s11 + t02 * s12
        c = t10 * s10 + t11 * s11 + t12 * s12 + f32(COV2D_BLUR)
        det = a * c - b * b
        if not det > 0:
            continue
        inv_det = f32(1.0) / det
        mid = f32(0.5) * (a + c)
        radius = np.ceil(f32(SIGMA_EXTENT) * np.sqrt(mid + np.sqrt(max(f32(0.1), mid * mid - det))))
        rx = min(radius, np.ceil(alpha_reach[i] * np.sqrt(a)))
        ry = min(radius, np.ceil(alpha_reach[i] * np.sqrt(c)))
        splat[i, 0], splat[i, 1] = u, v
        splat[i, 2], splat[i, 3], splat[i, 4] = c * inv_det, -b * inv_det, a * inv_det
        splat[i, 5] = opacities[i]
        x0 = max(f32(0.0), np.ceil(u - rx - f32(0.5)))
        x1 = min(f32(width - 1), np.floor(u + rx - f32(0.5)))
        y0 = max(f32(0.0), np.ceil(v - ry - f32(0.5)))
        y1 = min(f32(height - 1), np.floor(v + ry - f32(0.5)))
        if x0 <= x1 and y0 <= y1:
            bounds[i, 0], bounds[i, 1], bounds[i, 2], bounds[i, 3] = np.int32(x0), np.int32(x1), np.int32(y0), np.int32(y1)


@numba.njit(parallel=True, cache=True)
def _depth_keys(depth_bits, splat, bounds, key):
    # Positive float32 depths order like their bit patterns; the index breaks ties.
    for i in numba.prange(key.shape[0]):
        if splat[i, 5] >= np.float32(ALPHA_MIN) and bounds[i, 0] <= bounds[i, 1]:
            key[i] = (np.uint64(depth_bits[i]) << np.uint64(32)) | np.uint64(i)
        else:
            key[i] = np.uint64(0xFFFFFFFFFFFFFFFF)


@dataclass(frozen=True)
class ProjectedCPU:
    """:class:`Projected` as numpy arrays packed for the CPU back end.

    Attributes
    ----------
    splat : (N, 6) float32
        u, v, conic a, b, c, opacity (opacity 0 for a culled Gaussian).
    bounds : (N, 4) int32
        Inclusive footprint box x0, x1, y0, y1 clipped to the image; x0 > x1 when empty.
    center_px : (N,) int64
    depth : (N,) float32
    key : (N,) uint64
        depth bits << 32 | index for Gaussians that can contribute, all ones for the others.
    """

    splat: np.ndarray
    bounds: np.ndarray
    center_px: np.ndarray
    depth: np.ndarray
    key: np.ndarray

    def order(self) -> np.ndarray:
        """Front-to-back indices of the Gaussians that can contribute; equal depths by index.

        The keys are unique, so numpy's fast (SIMD, unstable) sort gives the stable order.
        """
        keys = np.sort(self.key)
        live = int(np.searchsorted(keys, np.uint64(0xFFFFFFFFFFFFFFFF)))
        return (keys[:live] & np.uint64(0xFFFFFFFF)).astype(np.int64)


def project_cpu(prepared: PreparedScene, camera: Camera, near: float = DEFAULT_NEAR) -> ProjectedCPU:
    """:func:`project` for a CPU PreparedScene, as one parallel numba pass."""
    check_camera(camera)
    if not near > 0:
        raise PairGSError(f"near plane must be > 0, got {near}")
    n = len(prepared)
    out = ProjectedCPU(splat=np.empty((n, 6), np.float32), bounds=np.empty((n, 4), np.int32),
                       center_px=np.empty(n, np.int64), depth=np.empty(n, np.float32),
                       key=np.empty(n, np.uint64))
    f32 = np.float32
    _project_kernel(prepared.means.numpy(), prepared.cov3d.numpy(), prepared.opacities.numpy(), prepared.alpha_reach,
                    camera.rotation.astype(np.float32), camera.translation.astype(np.float32),
                    f32(camera.fx), f32(camera.fy), f32(camera.cx), f32(camera.cy), camera.width,
                    camera.height, f32(near), f32(FRUSTUM_CLAMP * 0.5 * camera.width / camera.fx),
                    f32(FRUSTUM_CLAMP * 0.5 * camera.height / camera.fy),
                    out.splat, out.bounds, out.center_px, out.depth)
    _depth_keys(out.depth.view(np.uint32), out.splat, out.bounds, out.key)
    return out


def depth_order(projected: Projected) -> torch.Tensor:
    """Indices of the Gaussians that can contribute (radius > 0, opacity ≥ 1/255), front to back;
    equal depths keep index order."""
    live = torch.nonzero((projected.radius > 0) & (projected.opacity >= ALPHA_MIN)).flatten()
    order = torch.sort(projected.depth[live], stable=True).indices
    return live[order]


def footprint_bounds(projected: Projected, width: int, height: int):
    """Inclusive pixel ranges (x0, x1, y0, y1), each (N,) int64, of the footprint box clipped to
    the image: pixel x is inside when |x + 0.5 − u| ≤ extent_x. Empty when x0 > x1 or y0 > y1."""
    rx, ry = projected.extent.to(projected.xy.dtype).unbind(1)
    u, v = projected.xy[:, 0], projected.xy[:, 1]
    x0 = torch.clamp(torch.ceil(u - rx - 0.5), min=0).to(torch.int64)
    x1 = torch.clamp(torch.floor(u + rx - 0.5), max=width - 1).to(torch.int64)
    y0 = torch.clamp(torch.ceil(v - ry - 0.5), min=0).to(torch.int64)
    y1 = torch.clamp(torch.floor(v + ry - 0.5), max=height - 1).to(torch.int64)
    return x0, x1, y0, y1


def as_numpy(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().cpu().numpy()
