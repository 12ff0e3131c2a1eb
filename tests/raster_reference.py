"""A brute-force reference of the compositing contract, independent of the library's code.

Per pixel: every Gaussian, sorted by depth, evaluated in float64 with the INRIA formulas; no
tiles, no bands, no skipping beyond what the contract itself says.
"""

import math

import numpy as np
import pytest


def _rotation(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def reference(scene, camera, near=0.01):
    n, width, height = len(scene), camera.width, camera.height
    R, t = camera.rotation, camera.translation
    gauss = []
    center_px = np.full(n, -1, np.int64)
    for i in range(n):
        p = R @ scene.means[i].astype(np.float64) + t
        if p[2] <= near:
            continue
        u = camera.fx * p[0] / p[2] + camera.cx
        v = camera.fy * p[1] / p[2] + camera.cy
        if 0 <= u < width and 0 <= v < height:
            center_px[i] = int(v) * width + int(u)
        lim_x, lim_y = 1.3 * 0.5 * width / camera.fx, 1.3 * 0.5 * height / camera.fy
        tx = min(max(p[0] / p[2], -lim_x), lim_x) * p[2]
        ty = min(max(p[1] / p[2], -lim_y), lim_y) * p[2]
        J = np.array([[camera.fx / p[2], 0, -camera.fx * tx / p[2] ** 2],
                      [0, camera.fy / p[2], -camera.fy * ty / p[2] ** 2]])
        M = _rotation(scene.quats[i].astype(np.float64)) * scene.scales[i].astype(np.float64)
        cov = J @ R @ (M @ M.T) @ R.T @ J.T + 0.3 * np.eye(2)
        det = cov[0, 0] * cov[1, 1] - cov[0, 1] ** 2
        if det <= 0:
            continue
        mid = 0.5 * (cov[0, 0] + cov[1, 1])
        radius = math.ceil(3 * math.sqrt(mid + math.sqrt(max(0.1, mid * mid - det))))
        gauss.append((p[2], i, u, v, np.linalg.inv(cov), radius, float(scene.opacities[i])))
    gauss.sort(key=lambda g: (g[0], g[1]))
    weight = np.zeros(n)
    per_pixel = np.zeros((n, height * width))
    max_w = np.zeros(n)
    max_px = np.full(n, -1, np.int64)
    id_map = np.full((height, width), -1, np.int64)
    alpha_map = np.zeros((height, width))
    rgb = np.zeros((height, width, 3))
    colors = scene.colors.astype(np.float64)
    for y in range(height):
        for x in range(width):
            T, best = 1.0, 0.0
            for _, i, u, v, conic, radius, o in gauss:
                d = np.array([x + 0.5 - u, y + 0.5 - v])
                if abs(d[0]) > radius or abs(d[1]) > radius:
                    continue
                power = -0.5 * d @ conic @ d
                if power > 0:
                    continue
                a = min(0.99, o * math.exp(power))
                if a < 1 / 255:
                    continue
                if T * (1 - a) < 1e-4:
                    break
                w = a * T
                T *= 1 - a
                weight[i] += w
                per_pixel[i, y * width + x] = w
                rgb[y, x] += w * colors[i]
                if w > max_w[i]:
                    max_w[i], max_px[i] = w, y * width + x
                if w > best:
                    best, id_map[y, x] = w, i
            alpha_map[y, x] = 1 - T
    return {"weight": weight, "per_pixel": per_pixel, "max_w": max_w, "max_px": max_px, "id_map": id_map, "alpha": alpha_map,
            "rgb": rgb, "center_px": center_px}


def assert_matches_reference(stats, ref):
    """A ViewStats equals the reference up to float32 rounding; max_px and id_map may differ only
    at exact ties (and id_map at no more than 1 % of the pixels)."""
    np.testing.assert_allclose(stats.weight, ref["weight"], atol=1e-4)
    np.testing.assert_allclose(stats.alpha, ref["alpha"], atol=1e-4)
    np.testing.assert_array_equal(stats.center_px, ref["center_px"])
    per_pixel = ref["per_pixel"]
    for i in np.nonzero(stats.max_px != ref["max_px"])[0]:  # only exact ties may differ
        assert stats.max_px[i] >= 0 and ref["max_px"][i] >= 0
        assert per_pixel[i, stats.max_px[i]] == pytest.approx(per_pixel[i, ref["max_px"][i]], abs=1e-6)
    differ = np.nonzero(stats.id_map.ravel() != ref["id_map"].ravel())[0]
    for p in differ:
        a, b = stats.id_map.ravel()[p], ref["id_map"].ravel()[p]
        assert a >= 0 and b >= 0 and per_pixel[a, p] == pytest.approx(per_pixel[b, p], abs=1e-6)
    assert len(differ) <= 0.01 * stats.id_map.size
