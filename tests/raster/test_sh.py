"""View-dependent SH colour (INRIA 3DGS conventions) for renders."""

import numpy as np
import pytest
from conftest import random_scene

from pairgs_ros.io.cameras.camera import Camera
from pairgs_ros.io.cameras.rigs import look_at
from pairgs_ros.io.scene import SH_C0, GaussianScene
from pairgs_ros.raster import render
from pairgs_ros.raster.sh import SH_C1, sh_basis, sh_colors


def _camera(eye, target=(0.0, 0.0, 0.0), size=32):
    return Camera(world_to_camera=look_at(eye, target), fx=30, fy=30, cx=size / 2, cy=size / 2, width=size,
                  height=size)


def _fibonacci_sphere(n):
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5 ** 0.5) * k
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def test_basis_is_orthonormal_on_the_sphere():
    basis = sh_basis(_fibonacci_sphere(20000), 3).astype(np.float64)
    gram = 4 * np.pi * basis.T @ basis / len(basis)
    np.testing.assert_allclose(gram, np.eye(16), atol=2e-3)


def test_degree_zero_is_the_dc_colour():
    scene = random_scene(n=50, degree=0)
    expected = np.maximum(SH_C0 * scene.sh[:, 0] + 0.5, 0)
    np.testing.assert_allclose(sh_colors(scene, _camera((0, 0, -5.0))), expected, atol=1e-6)


def test_degree_one_depends_on_the_viewing_direction():
    sh = np.zeros((1, 4, 3), np.float32)
    sh[0, 3] = (1.0, 0.0, -1.0)  # the coefficient of −C1·x
    scene = GaussianScene(means=np.zeros((1, 3)), quats=[[1, 0, 0, 0]], log_scales=np.zeros((1, 3)),
                          opacity_logits=[0.0], sh=sh)
    # direction = mean − camera centre: from +x it is −x, so −C1·x = +C1
    np.testing.assert_allclose(sh_colors(scene, _camera((4.0, 0, 0))), [[0.5 + SH_C1, 0.5, 0.5 - SH_C1]], atol=1e-6)
    np.testing.assert_allclose(sh_colors(scene, _camera((-4.0, 0, 0))), [[0.5 - SH_C1, 0.5, 0.5 + SH_C1]], atol=1e-6)
    np.testing.assert_allclose(sh_colors(scene, _camera((0, 0, 4.0))), [[0.5, 0.5, 0.5]], atol=1e-6)


@pytest.mark.parametrize("degree", [1, 3])
def test_render_with_sh_colours(degree):
    scene = random_scene(n=300, degree=degree)
    camera = _camera((0, 0, -6.0))
    rgb, alpha = render(scene, camera, colors=sh_colors(scene, camera))
    dc, _ = render(scene, camera)
    assert rgb.shape == (32, 32, 3) and alpha.max() > 0.5
    assert np.abs(rgb - dc).max() > 0.01  # the higher bands change the picture
