import pathlib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
REAL_DATA = ROOT.parent / "shared" / "data" / "real"


@pytest.fixture
def real_data():
    """The shared real sample files; tests using them skip on a fresh clone without ../shared."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"{REAL_DATA} is absent")
    return REAL_DATA


def random_scene(n=200, seed=0, degree=0, normals=False):
    from pairgs_ros.io.scene import GaussianScene

    rng = np.random.default_rng(seed)
    k = (degree + 1) ** 2
    return GaussianScene(
        means=rng.normal(size=(n, 3)), quats=_unit(rng.normal(size=(n, 4))),
        log_scales=rng.normal(-3, 0.5, size=(n, 3)), opacity_logits=rng.normal(0, 2, size=n),
        sh=rng.normal(0, 0.5, size=(n, k, 3)), normals=rng.normal(size=(n, 3)) if normals else None)


def cube_scene(n, seed, spread=1.0, scale=(0.02, 0.25)):
    """A random scene from linear parameters: centres uniform in [−spread, spread]³, scales
    uniform in ``scale``, opacities in [0.05, 1], random rotations and colours."""
    from pairgs_ros.io.scene import GaussianScene

    rng = np.random.default_rng(seed)
    return GaussianScene.from_arrays(rng.uniform(-spread, spread, (n, 3)), rng.normal(size=(n, 4)),
                                     rng.uniform(*scale, (n, 3)), rng.uniform(0.05, 1, n), rng.uniform(0, 1, (n, 3)))


def _unit(q):
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.fixture(scope="session")
def minilm():
    """The offline MiniLM text encoder, loaded once per test session (a few seconds)."""
    from pairgs_ros.encoders import make_encoder

    return make_encoder("minilm")


@pytest.fixture(scope="session")
def toy_scene_dir(tmp_path_factory, minilm):
    """A toy tabletop with language features (box and mug merged in every 4th view)."""
    from pairgs_ros.synthetic.toy import make_toy_scene, write_toy_scene

    folder = tmp_path_factory.mktemp("toy") / "scene"
    toy = make_toy_scene(n_gaussians=15000, n_views=20, width=160, height=120, seed=0)
    write_toy_scene(toy, folder, encoder=minilm)
    return folder, toy


@pytest.fixture
def copy_toy_scene(toy_scene_dir, tmp_path):
    """``copy_toy_scene(name="scene")``: a new copy of the toy scene at ``tmp_path / name``
    without its model cache, for tests that change the scene or build it anew."""
    import shutil

    def copy(name: str = "scene"):
        target = tmp_path / name
        shutil.copytree(toy_scene_dir[0], target, ignore=shutil.ignore_patterns(".pairgs_cache"))
        return target

    return copy


#: The ranges of four public trained captures (kNN rows: of the three complete ones, which
#: train-1000's scattered first records are not; the overhang row: of donut_fused.ply and
#: playbot_lod3_sog, 0.005 and 0.019); the bounds are given to two digits.
CAPTURE_RANGES = {"log_max_scale_spread": (1.7, 2.9), "log_anisotropy_q50": (1.2, 3.5),
                  "log_anisotropy_q90": (2.2, 5.8), "opacity_q50": (0.17, 0.65), "opacity_below_0.1": (0.12, 0.35),
                  "log_knn8_spread": (1.4, 1.9), "max_scale_per_knn8_q50": (1.2, 1.5),
                  "overhang_beyond_largest_30": (0.0, 0.02)}
#: rows a scattered subset of a capture (train-1000.ply) says nothing about: its centres' neighbours
KNN_ROWS = ("log_knn8_spread", "max_scale_per_knn8_q50", "overhang_beyond_largest_30")


@pytest.fixture(scope="session")
def outside_captures():
    """``outside_captures(shape, knn=True)``: the statistics of a ``shape`` object (``pairgs
    inspect --stats``) that lie outside the trained captures' range, rounded, by name; the kNN
    rows only with ``knn``. Shared by the statistics' tests and the generator's."""
    def outside(shape, knn=True):
        row = {"log_max_scale_spread": shape["log_max_scale_per_extent"]["spread"],
               "log_anisotropy_q50": shape["log_anisotropy"]["q10_q50_q90"][1],
               "log_anisotropy_q90": shape["log_anisotropy"]["q10_q50_q90"][2],
               "opacity_q50": shape["opacity"]["q10_q50_q90"][1], "opacity_below_0.1": shape["opacity"]["below_0.1"],
               "log_knn8_spread": shape["log_knn8_distance"]["spread"],
               "max_scale_per_knn8_q50": shape["max_scale_per_knn8"]["q10_q50_q90"][1],
               "overhang_beyond_largest_30": shape["overhang"]["beyond_largest_30"]}
        return {key: round(row[key], 3) for key, (low, high) in CAPTURE_RANGES.items()
                if (knn or key not in KNN_ROWS) and not low <= round(row[key], 2) <= high}
    return outside
