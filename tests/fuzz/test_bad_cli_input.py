"""Bad input through the CLI in process: the table, flipped bits in a model file, the umask."""

import os

import numpy as np
import pytest

from pairgs_ros.cache import SegmentationModel
from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError

from fuzz import newcomer_cases
from fuzz.cases import CASES as TABLE
from fuzz.sandbox import Work

CASES = TABLE + newcomer_cases.CASES


@pytest.mark.parametrize("case", CASES, ids=[case.id for case in CASES])
def test_bad_input_through_the_cli(case, fuzz_scene, tmp_path, monkeypatch, capsys):
    work = Work(fuzz_scene, tmp_path, monkeypatch)
    if case.prepare is not None:
        case.prepare(work)
    rc = main(case.command(work))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert rc == case.rc, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{case.kind}: ") and case.text in lines[0], err
    assert len(lines[0]) < 400, "the message echoes too much"
    assert "allow_pickle" not in err  # numpy's keyword means nothing to a user
    assert not any(line.startswith(("error:", "warning:")) for line in out.splitlines())
    if case.check is not None:
        case.check(work, out)


def test_the_table_covers_forty_kinds():
    assert len({case.id for case in CASES}) == len(CASES) >= 40


def test_no_flipped_bit_in_a_model_file_goes_unnoticed(fuzz_scene, tmp_path):
    """Any one flipped bit either leaves the model exactly as saved (a byte no reader uses) or
    is one PairGSError: never a model with other numbers."""
    _, data = fuzz_scene
    path = tmp_path / "model.npz"
    path.write_bytes(data)
    original = SegmentationModel.load(path)
    rng = np.random.default_rng(0)
    errors = 0
    for offset in rng.choice(len(data), 150, replace=False):
        path.write_bytes(data[:offset] + bytes([data[offset] ^ (1 << int(rng.integers(8)))]) + data[offset + 1:])
        try:
            model = SegmentationModel.load(path)
        except PairGSError as exc:
            assert "\n" not in str(exc)
            errors += 1
            continue
        assert model.key == original.key and model.info == original.info
        for name in ("node_features", "node_valid", "gaussian_weight", "view_centres"):
            np.testing.assert_array_equal(getattr(model, name), getattr(original, name))
        np.testing.assert_array_equal(model.tree.member_index, original.tree.member_index)
    assert errors > 100  # almost every byte is data: most flips are caught, not ignored


def test_output_files_honour_the_umask(fuzz_scene, tmp_path, monkeypatch, capsys):
    work = Work(fuzz_scene, tmp_path, monkeypatch)
    work.model()
    old = os.umask(0o027)
    try:
        assert main(["query", str(work.scene), "red ball", "--out", str(tmp_path / "t.ply"),
                     "--png", str(tmp_path / "t.png")]) == 0
        assert main(["build", str(work.scene), "--cache-dir", str(tmp_path / "cache")]) == 0
    finally:
        os.umask(old)
    capsys.readouterr()
    written = [tmp_path / "t.ply", tmp_path / "t.png", *(tmp_path / "cache").iterdir()]
    assert [oct(p.stat().st_mode & 0o777) for p in written] == [oct(0o640)] * 3
