import json

import pytest

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.synthetic.options import SynthOptions


def test_out_of_range_options_are_errors_naming_them():
    with pytest.raises(PairGSError, match="unknown object name.*spaceship"):
        SynthOptions(objects=("mug", "spaceship"))
    with pytest.raises(PairGSError, match="out of range"):
        SynthOptions(n_gaussians=10)
    with pytest.raises(PairGSError, match="merge_rate must lie in"):
        SynthOptions(merge_rate=1.5)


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
