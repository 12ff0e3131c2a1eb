"""Bad input of every kind seen so far, through the CLI (in process and as a real process) and the
node: each ends in its exit code or status, exactly one message line (``error:`` / ``warning:``)
and no traceback; inputs that used to be silently wrong now say so.

Kinds tested elsewhere and not repeated here: damaged splat files of each format
(tests/io/test_formats.py, test_scene.py), bad COLMAP / cameras.json fields (tests/io/test_cameras.py),
bad transforms.json fields (tests/io/test_nerfstudio.py), mismatched feature files
(tests/io/test_features.py), bad queries to a running node (tests/ros/test_node.py) and bad node
configurations, signals and kill -9 (tests/ros/test_faults.py).
"""

from pathlib import Path

import pytest

from pairgs_ros.params import PairGSParams


@pytest.fixture(scope="package")
def fuzz_scene(tmp_path_factory, minilm):
    """A small toy scene (3000 Gaussians, 8 views of 64×48) and the bytes of its built model."""
    from pairgs_ros.synthetic.toy import make_toy_scene, write_toy_scene
    from pairgs_ros.pipeline import build

    folder = tmp_path_factory.mktemp("fuzz") / "scene"
    write_toy_scene(make_toy_scene(n_gaussians=3000, n_views=8, width=64, height=48, seed=0), folder, encoder=minilm)
    model = build(folder, PairGSParams(), cache_dir=str(tmp_path_factory.mktemp("fuzz_cache")), progress=False)
    return folder, Path(model.info["cache"]).read_bytes()
