"""View-dependent colour: the Gaussians' spherical harmonics evaluated towards a camera.

The real SH basis to degree 3 with the constants and sign conventions of the INRIA 3DGS
renderer; colour = Σ basis · coefficient + 0.5, clamped at 0 (not at 1, as the reference does).
"""

from __future__ import annotations

import numpy as np

from ..io.cameras.camera import Camera
from ..io.scene import SH_C0, GaussianScene

SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
SH_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
         -0.4570457994644658, 1.445305721320277, -0.5900435899266435)


def sh_basis(directions: np.ndarray, degree: int) -> np.ndarray:
    """(N, (degree+1)²) real SH basis of unit ``directions`` (N, 3), INRIA 3DGS ordering."""
    x, y, z = (directions[:, i] for i in range(3))
    columns = [np.full_like(x, SH_C0)]
    if degree >= 1:
        columns += [-SH_C1 * y, SH_C1 * z, -SH_C1 * x]
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        columns += [SH_C2[0] * x * y, SH_C2[1] * y * z, SH_C2[2] * (2 * zz - xx - yy), SH_C2[3] * x * z,
                    SH_C2[4] * (xx - yy)]
    if degree >= 3:
        columns += [SH_C3[0] * y * (3 * xx - yy), SH_C3[1] * x * y * z, SH_C3[2] * y * (4 * zz - xx - yy),
                    SH_C3[3] * z * (2 * zz - 3 * xx - 3 * yy), SH_C3[4] * x * (4 * zz - xx - yy),
                    SH_C3[5] * z * (xx - yy), SH_C3[6] * x * (xx - 3 * yy)]
    return np.stack(columns, axis=1)


def sh_colors(scene: GaussianScene, camera: Camera) -> np.ndarray:
    """(N, 3) float32 RGB of each Gaussian seen from ``camera``'s centre (≥ 0)."""
    directions = scene.means - camera.center[None, :].astype(np.float32)
    norm = np.linalg.norm(directions, axis=1, keepdims=True)
    directions = directions / np.where(norm > 0, norm, np.float32(1.0))
    rgb = np.einsum("nk,nkc->nc", sh_basis(directions, scene.sh_degree), scene.sh) + np.float32(0.5)
    return np.maximum(rgb, 0.0).astype(np.float32)
