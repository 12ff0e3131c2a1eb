import os

import numpy as np
import pytest

from pairgs_ros.io.atomic import atomic_path, atomic_write_text


def test_success_replaces_the_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "out.txt"
    atomic_write_text(target, "first")
    atomic_write_text(target, "second")
    assert target.read_text() == "second"
    assert os.listdir(target.parent) == ["out.txt"]


def test_failure_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    target = tmp_path / "model.npz"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as handle:
                handle.write(b"half a")
            raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["model.npz"]


def test_temporary_keeps_the_extension_for_writers_that_dispatch_on_it(tmp_path):
    target = tmp_path / "arrays.npz"
    with atomic_path(target) as tmp:
        assert tmp.endswith(".npz") and os.path.dirname(tmp) == str(tmp_path)
        np.savez(tmp, a=np.arange(3))  # numpy would append .npz to any other name
    with np.load(target) as data:
        assert data["a"].tolist() == [0, 1, 2]


def test_new_files_honour_the_umask_and_replaced_files_keep_their_mode(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "new.txt", "x")
    finally:
        os.umask(old)
    assert (os.stat(tmp_path / "new.txt").st_mode & 0o777) == 0o640
    os.chmod(tmp_path / "new.txt", 0o604)
    atomic_write_text(tmp_path / "new.txt", "y")
    assert (os.stat(tmp_path / "new.txt").st_mode & 0o777) == 0o604
