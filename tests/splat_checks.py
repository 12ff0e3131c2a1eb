"""Comparisons of decoded splats for the format tests: within a format's quantisation, bit-equal,
and in the same splat order as a reference."""

import numpy as np
from scipy.spatial import cKDTree

from pairgs_ros.cli import main
from pairgs_ros.io.scene import read_ply


def match_order(reference, scene, max_distance):
    """``reference`` reordered to ``scene``'s splat order (writers re-sort splats), by nearest centre."""
    distance, index = cKDTree(reference.means).query(scene.means)
    assert distance.max() <= max_distance and len(set(index)) == len(scene)
    return reference.subset(index)


def angle_deg(a, b):
    """Per splat, the angle in degrees between two scenes' rotations."""
    dot = np.abs((a.quats.astype(np.float64) * b.quats).sum(1))
    return np.degrees(2 * np.arccos(np.clip(dot, 0, 1)))


def quat_error(a, b):
    """Per splat, the largest component difference of two quaternions, up to sign."""
    return np.minimum(np.abs(a.quats - b.quats).max(1), np.abs(a.quats + b.quats).max(1))


def assert_close(scene, reference, means, log_scales, opacity, dc, rest, angle):
    """Within each field's quantisation (maximum absolute errors; ``angle`` in degrees); the SH
    rest is compared (and the degree must agree) unless ``rest`` is None."""
    assert len(scene) == len(reference)
    assert rest is None or scene.sh_degree == reference.sh_degree
    assert np.abs(scene.means - reference.means).max() <= means
    assert np.abs(scene.log_scales - reference.log_scales).max() <= log_scales
    assert np.abs(scene.opacities - reference.opacities).max() <= opacity
    if dc is not None:
        assert np.abs(scene.sh[:, 0] - reference.sh[:, 0]).max() <= dc
    if rest is not None:
        assert np.abs(scene.sh[:, 1:] - reference.sh[:, 1:]).max() <= rest
    assert angle_deg(scene, reference).max() <= angle


def assert_same(a, b):
    """Bit-equal stored parameters (quaternions up to sign and float32 rounding)."""
    assert len(a) == len(b) and a.sh_degree == b.sh_degree
    for name in ("means", "log_scales", "opacity_logits", "sh"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert quat_error(a, b).max() < 1e-6


def convert(tmp_path, source, name="converted.ply"):
    """``pairgs convert source`` to a PLY in ``tmp_path``, read back."""
    out = tmp_path / name
    assert main(["convert", str(source), str(out)]) == 0
    return read_ply(out)


def assert_decodes_like(theirs, ours):
    """splat-transform's decoding (``theirs``, a PLY it wrote) equals ours bit for bit, except
    opacity logits, which it leaves infinite at bytes 0 and 255."""
    for name in ("means", "log_scales", "sh"):
        np.testing.assert_allclose(getattr(ours, name), getattr(theirs, name), atol=1e-6, err_msg=name)
    assert np.abs(ours.opacities - theirs.opacities).max() <= 0.5 / 255 + 1e-6
    assert quat_error(ours, theirs).max() < 1e-6
