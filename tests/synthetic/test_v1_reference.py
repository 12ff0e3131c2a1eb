"""``pairgs synth --options v1`` keeps making the first emulation's scenes, pinned against a
reference computed from the generator before emulation v2 (commit a312418)."""

import json
from importlib.resources import files
from pathlib import Path

import numpy as np

from pairgs_ros.cli import main

REFERENCE = Path(__file__).with_name("v1_reference.json")
OPTIONS = "gt/options.json"
SMALL = ["--size", "10000", "--views", "3", "--eval-views", "1", "--width", "64", "--height", "48", "--seed", "5"]


def _flatten(value, numbers=None, texts=None):
    """(numbers, strings) of a parsed JSON value, in document order (keys among the strings)."""
    numbers, texts = ([], []) if numbers is None else (numbers, texts)
    if isinstance(value, dict):
        for key, item in value.items():
            texts.append(key)
            _flatten(item, numbers, texts)
    elif isinstance(value, list):
        for item in value:
            _flatten(item, numbers, texts)
    elif isinstance(value, str):
        texts.append(value)
    elif value is not None:
        numbers.append(float(value))
    return numbers, texts


def fingerprints(folder: Path) -> dict:
    """Per array of a scene folder (npz members, npy files, PLY vertex columns, the numbers and
    the strings of JSON files): its shape, sum, a sum weighted by fixed pseudo-random weights and
    the sum of absolute values. Sums rather than hashes of the bytes, so that the last-bit float
    differences between CPUs (vectorised exp and log, BLAS kernels of the text encoder) pass,
    while any changed draw or value moves them far beyond the tolerance."""
    from plyfile import PlyData

    arrays = {}
    for path in sorted(folder.rglob("*")):
        name = str(path.relative_to(folder))
        if path.suffix == ".npz":
            with np.load(path) as data:
                arrays.update({f"{name}:{key}": data[key] for key in data})
        elif path.suffix == ".npy":
            arrays[name] = np.load(path)
        elif path.suffix == ".ply":
            vertex = PlyData.read(str(path))["vertex"].data
            arrays.update({f"{name}:{key}": vertex[key] for key in vertex.dtype.names})
        elif name == OPTIONS:
            continue  # it lists every option, also those added since; checked against v1.json instead
        elif path.suffix == ".json":
            numbers, texts = _flatten(json.loads(path.read_text()))
            arrays[f"{name}:numbers"] = np.array(numbers, np.float64)
            arrays[f"{name}:texts"] = np.frombuffer("\n".join(texts).encode(), np.uint8)
    prints = {}
    for name, array in arrays.items():
        values = array.astype(np.float64).ravel()
        weights = (np.arange(values.size, dtype=np.int64) * 2654435761 % 1000) / 1000.0 - 0.5
        prints[name] = [list(array.shape), float(values.sum()), float(values @ weights), float(np.abs(values).sum())]
    return prints


def test_v1_options_give_the_pinned_scene(tmp_path, minilm):
    assert main(["synth", str(tmp_path / "v1"), "--options", "v1", *SMALL]) == 0
    got, want = fingerprints(tmp_path / "v1"), json.loads(REFERENCE.read_text())
    assert sorted(got) == sorted(want)
    assert any(name.endswith(".ply:x") for name in got) and any(name.endswith(".npy") for name in got)
    recorded, shipped = json.loads((tmp_path / "v1" / OPTIONS).read_text()), json.loads(
        (files("pairgs_ros.synthetic") / "presets" / "v1.json").read_text())
    sized = {"n_gaussians", "train_views", "eval_views", "width", "height"}  # SMALL sets them
    assert {k: v for k, v in recorded.items() if k in shipped and k not in sized} == \
        {k: v for k, v in shipped.items() if k not in sized}
    for name, (shape, total, weighted, magnitude) in want.items():
        assert got[name][0] == shape, name
        assert np.abs(np.subtract(got[name][1:3], [total, weighted])).max() <= 1e-6 * magnitude + 1e-9, name
