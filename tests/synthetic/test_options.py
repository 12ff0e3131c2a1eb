import hashlib
import json

import numpy as np
import pytest

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.synthetic.options import SynthOptions, shipped_options


def test_out_of_range_options_are_errors_naming_them():
    with pytest.raises(PairGSError, match="unknown object name.*spaceship"):
        SynthOptions(objects=("mug", "spaceship"))
    with pytest.raises(PairGSError, match="out of range"):
        SynthOptions(n_gaussians=10)
    with pytest.raises(PairGSError, match="merge_rate must lie in"):
        SynthOptions(merge_rate=1.5)
    with pytest.raises(PairGSError, match="leak_rate must lie in"):
        SynthOptions(leak_rate=-0.1)
    with pytest.raises(PairGSError, match="thin_px and leak_px must be at least 1"):
        SynthOptions(thin_px=0)
    with pytest.raises(PairGSError, match="clip_content must be > 0"):
        SynthOptions(clip_gap=-1.0)


def test_options_file_pins_the_emulation(tmp_path, minilm, capsys):
    options = tmp_path / "options.json"
    options.write_text(json.dumps({"part_split_rate": 0.6, "n_gaussians": 10000, "train_views": 2, "eval_views": 1,
                                   "width": 64, "height": 48}))
    assert main(["synth", str(tmp_path / "s"), "--options", str(options), "--views", "3"]) == 0
    recorded = json.loads((tmp_path / "s" / "gt" / "options.json").read_text())
    assert recorded["part_split_rate"] == 0.6 and recorded["train_views"] == 3  # the flag wins over the file
    assert recorded["merge_rate"] == SynthOptions().merge_rate and recorded["seed"] == 0
    for bad, message in [({"part_rate": 0.5}, "unknown option(s) part_rate"),
                         ({"train_views": 2.5}, "option train_views=2.5: expected int"),
                         ({"merge_rate": "high"}, "option merge_rate='high': expected float"),
                         ([1, 2], "expected a JSON object")]:
        options.write_text(json.dumps(bad))
        assert main(["synth", str(tmp_path / "t"), "--options", str(options)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and str(options) in err


SMALL = ["--size", "10000", "--views", "3", "--eval-views", "1", "--width", "64", "--height", "48", "--seed", "5"]


def _array_hashes(folder):
    """sha256 of every array (npz members, PLY vertex columns) and text file of a scene folder."""
    from plyfile import PlyData

    hashes = {}
    for path in sorted(folder.rglob("*")):
        name = str(path.relative_to(folder))
        if path.suffix == ".npz":
            with np.load(path) as data:
                hashes.update({f"{name}:{key}": hashlib.sha256(data[key].tobytes()).hexdigest() for key in data})
        elif path.suffix == ".ply":
            vertex = PlyData.read(str(path))["vertex"].data
            hashes.update({f"{name}:{key}": hashlib.sha256(vertex[key].tobytes()).hexdigest()
                           for key in vertex.dtype.names})
        elif path.is_file():
            hashes[name] = hashlib.sha256(path.read_bytes()).hexdigest()
    return hashes


def test_synth_makes_v2_scenes_and_v1_stays_reachable(tmp_path, minilm, capsys):
    assert main(["synth", str(tmp_path / "default"), *SMALL]) == 0
    assert main(["synth", str(tmp_path / "v2"), "--options", "v2", *SMALL]) == 0
    assert main(["synth", str(tmp_path / "v1"), "--options", "v1", *SMALL]) == 0
    default, v2, v1 = (_array_hashes(tmp_path / name) for name in ("default", "v2", "v1"))
    assert len(default) > 10 and any(key.endswith(".ply:x") for key in default)
    assert default == v2 and default != v1
    assert "v1" in shipped_options()
    assert main(["synth", str(tmp_path / "t"), "--options", "v0"]) == 2
    assert "error: v0: no such file (shipped options: v1, v2)" in capsys.readouterr().err

    # the v1 emulation's Gaussians are unlike a trained capture's: one opacity, no transparent
    # population, sizes of a narrow spread, points apart whose tips reach past each other
    # (docs/eval/emulation.md)
    capsys.readouterr()
    assert main(["inspect", str(tmp_path / "v1"), "--stats", "--json"]) == 0
    shape = json.loads(capsys.readouterr().out)["shape"]
    assert shape["opacity"]["below_0.1"] == 0 and shape["log_max_scale_per_extent"]["spread"] < 1.7
    assert shape["overhang"]["beyond_largest_30"] > 0.3  # captures: at most 0.02
    assert shape["up_axis"]["nearest"] == "+z" and shape["unseen_gaussians"] < 0.05 * 10000


def test_v2_gaussian_options_need_gaussian_model_2():
    with pytest.raises(PairGSError, match="room_fraction need gaussian_model 2"):
        SynthOptions(room_fraction=0.1)
    with pytest.raises(PairGSError, match="gaussian_model 3: expected 1 or 2"):
        SynthOptions(gaussian_model=3)
    with pytest.raises(PairGSError, match="silhouette_fit need gaussian_model 2"):
        SynthOptions(silhouette_fit=2.0)
    for bad in (-1.0, float("nan")):
        with pytest.raises(PairGSError, match="silhouette_fit >= 0"):
            SynthOptions(gaussian_model=2, silhouette_fit=bad)
    with pytest.raises(PairGSError, match="fractions together exceed 0.8"):
        SynthOptions(gaussian_model=2, room_fraction=0.5, transparent_fraction=0.4)
    v1, v2 = SynthOptions.from_json("v1"), SynthOptions.from_json("v2")
    assert v1.gaussian_model == 1 and v2.gaussian_model == 2 and v2.room_fraction > 0
    assert shipped_options() == ("v1", "v2")
