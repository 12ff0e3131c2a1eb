import pytest


@pytest.fixture(scope="session")
def toy_model(toy_scene_dir, tmp_path_factory):
    """The toy scene with its model built once, in its own cache folder: nodes start from it."""
    from pairgs_ros.params import PairGSParams
    from pairgs_ros.pipeline import build

    folder, toy = toy_scene_dir
    cache = tmp_path_factory.mktemp("node_cache")
    model = build(folder, PairGSParams(), cache_dir=str(cache), progress=False)
    return folder, toy, cache, model
