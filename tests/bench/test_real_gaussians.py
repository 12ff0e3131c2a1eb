"""The real-Gaussian timing workload: tiling, the camera rings, the colour segments, the scene
folder it writes, and the rasterizer case on it."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, cube_scene

from pairgs_ros.bench import real_gaussians
from pairgs_ros.bench.real_gaussians import case_raster_gaussians, ring_cameras, segment, tile, write_timing_scene


def test_tile_copies_the_scene_on_a_grid_to_the_size_asked_for():
    scene = cube_scene(1000, 0)
    tiled, copies = tile(scene, 4500)
    assert len(tiled) == 4500 and copies == 5
    low, high = np.percentile(scene.means, 1, axis=0), np.percentile(scene.means, 99, axis=0)
    offsets = tiled.means.reshape(-1, 3)[: 4000].reshape(4, 1000, 3) - scene.means
    # each copy is the scene moved rigidly in x–y by a whole step (1.1 × its robust extent)
    np.testing.assert_allclose(offsets - offsets[:, :1], 0, atol=1e-5)
    steps = offsets[:, 0] / (1.1 * (high - low))
    np.testing.assert_allclose(steps, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], atol=1e-5)
    np.testing.assert_array_equal(tiled.opacity_logits[4000:], scene.opacity_logits[:500])
    assert tile(scene, None)[0] is scene and len(tile(scene, 300)[0]) == 300


def test_ring_cameras_see_the_whole_box():
    scene, _ = tile(cube_scene(500, 1), 2000)
    low, high = np.percentile(scene.means, 1, axis=0), np.percentile(scene.means, 99, axis=0)
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    cameras = ring_cameras(scene, 12, 96, 72)
    assert len(cameras) == 12 and len({c.name for c in cameras}) == 12
    for camera in cameras:
        local = corners @ camera.rotation.T + camera.translation
        u = camera.fx * local[:, 0] / local[:, 2] + camera.cx
        v = camera.fy * local[:, 1] / local[:, 2] + camera.cy
        assert (local[:, 2] > 0).all() and (u >= 0).all() and (u <= 96).all() and (v >= 0).all() and (v <= 72).all()


def test_segment_splits_by_colour_and_connection_and_drops_specks():
    rgb = np.zeros((10, 12, 3), np.float32)
    rgb[:, :4] = (0.9, 0.1, 0.1)  # red on the left
    rgb[:, 8:] = (0.9, 0.1, 0.1)  # red again, not connected to the left
    rgb[:, 4:8] = (0.1, 0.1, 0.9)  # blue between
    rgb[0, 5] = (0.1, 0.9, 0.1)  # one green pixel: below MIN_SEGMENT
    alpha = np.ones((10, 12), np.float32)
    alpha[9] = 0.2  # the bottom row is not covered
    ids, colours = segment(rgb, alpha)
    assert len(colours) == 3 and len(set(colours.tolist())) == 2
    assert len({ids[0, 0], ids[0, 6], ids[0, 10]}) == 3
    assert colours[ids[0, 0]] == colours[ids[0, 10]] != colours[ids[0, 6]]
    assert ids[0, 5] == -1 and (ids[9] == -1).all()


def test_write_timing_scene_makes_a_scene_a_build_reads(tmp_path):
    from pairgs_ros.io.discovery import discover
    from pairgs_ros.io.scene import write_ply
    from pairgs_ros.pipeline import load_inputs

    source = tmp_path / "capture.ply"
    write_ply(cube_scene(800, 2, scale=(0.01, 0.06)), source)
    folder = tmp_path / "scene"
    described = write_timing_scene(str(folder), str(source), 2000, 4, 160, 116)
    assert described["size"] == 2000 and described["copies"] == 3 and described["source_shape"]["gaussians"] == 800
    inputs = load_inputs(discover(folder))
    assert len(inputs.scene) == 2000 and len(inputs.cameras) == 4 and inputs.dim == real_gaussians.FEATURE_DIM
    for level in inputs.levels:
        assert level.mask_ids.shape == (116, 160) and level.n_masks > 0
        np.testing.assert_allclose(np.linalg.norm(level.features, axis=1), 1, atol=1e-5)
    assert described["masks_per_view"] == pytest.approx(np.mean([lv.n_masks for lv in inputs.levels]))


def test_raster_case_counts_evaluations_of_the_tiled_scene(tmp_path):
    from pairgs_ros.io.scene import write_ply

    source = tmp_path / "capture.ply"
    write_ply(cube_scene(500, 3, scale=(0.01, 0.06)), source)
    result = case_raster_gaussians(str(source), 1200, 64, 48, views=3)
    assert result["gaussians"] == 1200 and result["views"] == 2 and result["resolution"] == "64x48"
    assert result["evaluations_per_view"] > 0 and result["evaluations_per_s"] > 0
    steps = result["step_ms_per_view"]
    assert set(steps) == {"project", "sort", "gather", "splat", "reduce"} and min(steps.values()) > 0


def test_bench_refuses_a_missing_splat_file_in_one_line(tmp_path):
    missing = tmp_path / "nothing.ply"
    result = subprocess.run([sys.executable, "-m", "pairgs_ros.bench", "raster", "--gaussians", str(missing),
                             "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [f"error: {missing}: no such file"]
    assert not (tmp_path / "out" / "raster.json").exists()
