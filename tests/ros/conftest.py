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


@pytest.fixture(scope="session")
def slow_scene(toy_scene_dir, tmp_path_factory):
    """The toy scene with every view repeated 24 times under new names: a build that takes long
    enough (even with numba's kernels cached) to be interrupted in the middle."""
    import json
    import shutil

    folder, _ = toy_scene_dir
    slow = tmp_path_factory.mktemp("slow") / "scene"
    shutil.copytree(folder, slow, ignore=shutil.ignore_patterns(".pairgs_cache"))
    cameras = json.loads((slow / "cameras.json").read_text())
    features = slow / "language_features"
    repeated = []
    for copy in range(24):
        for camera in cameras:
            name = f"{camera['img_name']}_{copy}"
            repeated.append(dict(camera, id=len(repeated), img_name=name))
            for suffix in ("_f.npy", "_s.npy"):
                shutil.copyfile(features / f"{camera['img_name']}{suffix}", features / f"{name}{suffix}")
    for camera in cameras:
        for suffix in ("_f.npy", "_s.npy"):
            (features / f"{camera['img_name']}{suffix}").unlink()
    (slow / "cameras.json").write_text(json.dumps(repeated))
    return slow
