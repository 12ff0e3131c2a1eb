"""The device paths (torch rasterizer, kNN, affinity, a whole build) against the CPU ones.

Every check runs twice: on the CPU, where it holds today, and on CUDA (marker ``cuda``, run by
``scripts/device-check`` as ``pytest -m cuda``), where it skips with the reason when torch sees
no device. The tolerances are the CPU parity tests'; a device that computes differently fails.
Only the whole build needs the scene generator (trimesh, a ray caster, MiniLM), which the lent
machine lacks: ``scripts/device-check`` leaves it out there.
"""

import numpy as np
import pytest
import torch
from conftest import cube_scene
from raster_reference import assert_matches_reference, reference
from scipy.spatial import cKDTree

from pairgs_ros.graph import EdgeSet, _drop_self, affinity, affinity_torch, knn_edges, knn_torch
from pairgs_ros.io.cameras.camera import Camera
from pairgs_ros.io.cameras.rigs import look_at
from pairgs_ros.raster import prepare, view_stats
from pairgs_ros.raster.stats import composite

NO_CUDA = "no CUDA device: torch.cuda.is_available() is False"
DEVICES = ["cpu", pytest.param("cuda", marks=[pytest.mark.cuda,
                                              pytest.mark.skipif(not torch.cuda.is_available(), reason=NO_CUDA)])]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("seed, spread", [(0, 1.0), (1, 0.5)])
def test_torch_rasterizer_matches_reference(device, seed, spread):
    scene = cube_scene(200, seed, spread=spread)
    camera = Camera(look_at((0, -3, 1), (0, 0, 0)), 40.0, 40.0, 20.0, 15.0, 40, 30, "cam")
    stats = view_stats(scene, camera, backend="torch", with_rgb=True, device=device)
    ref = reference(scene, camera)
    assert_matches_reference(stats, ref)
    np.testing.assert_allclose(stats.rgb, ref["rgb"], atol=1e-4)


@pytest.mark.parametrize("device", DEVICES)
def test_torch_rasterizer_matches_numba(device):
    # a random scene, not a generated one: the device machine has no scene generator
    scene = cube_scene(20000, 4, scale=(0.005, 0.05))
    camera = Camera(look_at((0, -3, 1), (0, 0, 0)), 150.0, 150.0, 80.0, 60.0, 160, 120, "cam")
    rng = np.random.default_rng(0)
    mask_ids = rng.integers(-1, 5, (120, 160))
    table = rng.normal(size=(5, 6)).astype(np.float32)
    cpu = composite(prepare(scene, "cpu"), camera, backend="numba", with_rgb=True, mask_ids=mask_ids,
                    mask_features=table)
    dev = composite(prepare(scene, device), camera, backend="torch", with_rgb=True, mask_ids=mask_ids,
                    mask_features=table)
    # The early stop is a threshold on T: rounding may flip it at a few pixels, which moves the
    # weight of a Gaussian just behind them.
    assert (np.abs(cpu.weight - dev.weight) <= 1e-4).mean() > 0.9995
    assert (np.abs(cpu.feature_sum - dev.feature_sum) <= 1e-3).mean() > 0.999
    np.testing.assert_allclose(cpu.alpha, dev.alpha, atol=1e-3)
    np.testing.assert_array_equal(cpu.center_px, dev.center_px)
    assert (cpu.id_map == dev.id_map).mean() > 0.99 and (cpu.max_px == dev.max_px).mean() > 0.99
    assert abs(cpu.evaluations - dev.evaluations) <= 1e-3 * cpu.evaluations
    assert cpu.footprint_pairs == dev.footprint_pairs


@pytest.mark.parametrize("device", DEVICES)
def test_knn_matches_kdtree(device):
    rng = np.random.default_rng(1)
    z = np.concatenate([rng.normal(size=(6000, 6)), rng.uniform(0, 3, (6000, 3))], axis=1).astype(np.float32)
    k = 10
    expected = _drop_self(np.asarray(cKDTree(z).query(z, k=k + 1)[1], np.int64), k)
    got = _drop_self(knn_torch(torch.as_tensor(z, device=device), k).cpu().numpy(), k)
    same = np.sort(got, axis=1) == np.sort(expected, axis=1)
    # Sets may differ only where the k-th and (k+1)-th neighbours are (nearly) equally far.
    for i in np.nonzero(~same.all(axis=1))[0]:
        far = lambda index: np.sort(np.linalg.norm(z[index] - z[i], axis=1))[-1]  # noqa: E731
        assert far(got[i]) == pytest.approx(far(expected[i]), rel=1e-4), i
    assert same.all(axis=1).mean() > 0.999
    if device != "cpu":  # the library entry point on the device
        edges = knn_edges(z, k=k, device=device)
        np.testing.assert_array_equal(edges.src, np.repeat(np.arange(len(z)), k))


@pytest.mark.parametrize("device", DEVICES)
def test_affinity_matches_numba(device):
    rng = np.random.default_rng(2)
    n, views, e = 3000, 40, 30000
    codes = rng.integers(-2, 6, (n, views)).astype(np.int16)
    weight = rng.uniform(0, 1, (n, views)).astype(np.float32)
    src, dst = np.sort(rng.integers(0, n, e)), rng.integers(0, n, e)
    expected = affinity(EdgeSet(src=src, dst=dst, k=10, mode="directed"), codes, weight)
    as_t = lambda a: torch.as_tensor(a, device=device)  # noqa: E731
    got = affinity_torch(as_t(src), as_t(dst), as_t(codes), as_t(weight)).cpu().numpy()
    np.testing.assert_allclose(got, expected, atol=1e-6)


def _matched_agreement(a, b) -> float:
    """Share of points whose deepest node in tree ``a`` corresponds to theirs in ``b``, nodes
    matched by largest overlap (−1, unclustered, matches only −1)."""
    la, lb = a.labels(), b.labels()
    pairs, counts = np.unique(np.stack([la, lb]), axis=1, return_counts=True)
    best = {}
    for (x, y), c in zip(pairs.T, counts):
        if c > best.get(x, (0, None))[0]:
            best[x] = (c, y)
    return sum(c for x, (c, y) in best.items() if (x == -1) == (y == -1)) / len(la)


@pytest.mark.parametrize("device", DEVICES)
def test_build_matches_cpu(device, toy_scene_dir, monkeypatch):
    """A whole build on the device against the CPU build. Stage IN's float32 rounding differs
    between the back ends (the early stop flips at a few pixels), so the trees may differ by a
    few border Gaussians; on the CPU param the torch rasterizer stands in for the device."""
    from pairgs_ros import pipeline
    from pairgs_ros.params import PairGSParams
    from pairgs_ros.raster import stats

    folder, _ = toy_scene_dir
    params = PairGSParams()
    cpu = pipeline.build(folder, params, device="cpu", use_cache=False, progress=False)
    if device == "cpu":
        monkeypatch.setattr(stats, "resolve_backend", lambda backend, dev: "torch")
    dev = pipeline.build(folder, params, device=device, use_cache=False, progress=False)
    assert dev.info["device"] == device
    assert abs(len(dev.tree) - len(cpu.tree)) <= max(2, 0.05 * len(cpu.tree)), (len(dev.tree), len(cpu.tree))
    assert _matched_agreement(cpu.tree, dev.tree) > 0.98
    assert _matched_agreement(dev.tree, cpu.tree) > 0.98


def test_compare_table_puts_cpu_figures_beside_the_device_ones(tmp_path):
    import json

    from pairgs_ros.bench.real_scale import compare_table

    stages = {"IN": 10.0, "SP": 2.0, "PA": 1.0, "HC": 1.0, "SR": 1.0}

    def result(case, device, scale):
        return {"case": case, "device": device, "seconds": {k: v * scale for k, v in stages.items()},
                "total_s": 15.0 * scale, "peak_rss_gb": 3.0, "nodes": 10}

    baseline = tmp_path / "cpu.json"
    baseline.write_text(json.dumps({"machine": "cpu box", "results": [result("a", "cpu", 1.0)]}))
    (tmp_path / "runs" / "1M").mkdir(parents=True)
    (tmp_path / "runs" / "1M" / "real_scale.json").write_text(json.dumps(
        {"machine": "gpu box", "results": [result("a", "cuda", 0.1), result("b", "cuda", 0.2)]}))
    lines = compare_table(str(tmp_path / "runs"), [str(baseline), str(tmp_path / "absent.json")]).splitlines()
    assert [line.split(" | ")[1] for line in lines[2:]] == ["gpu box (cuda)", "cpu box (cpu)", "gpu box (cuda)",
                                                            f"{baseline}, {tmp_path / 'absent.json'}: no such case"]
    assert "| 1.5 s |" in lines[2] and "| 15.0 s |" in lines[3]
