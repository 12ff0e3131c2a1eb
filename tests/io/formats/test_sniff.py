"""Sniffing: what a probe reads, and how often, while every format looks at one file."""

import builtins

import pytest
from conftest import random_scene

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.formats import sniff
from pairgs_ros.io.formats.registry import detect_format
from pairgs_ros.io.scene import write_ply


@pytest.fixture
def opened(monkeypatch):
    """The paths sniff opens, in order."""
    paths = []

    def counting_open(path, *args, **kwargs):
        paths.append(str(path))
        return builtins.open(path, *args, **kwargs)

    monkeypatch.setattr(sniff, "open", counting_open, raising=False)
    return paths


def test_a_file_is_opened_once_for_its_head_and_once_for_its_ply_header(tmp_path, opened):
    """Three PLY layouts and three other formats test the file: its first bytes and its header
    are each read once."""
    path = tmp_path / "scene.ply"
    write_ply(random_scene(n=4), path)
    assert detect_format(path) == "ply"
    assert opened == [str(path), str(path)]
    opened.clear()
    spz = tmp_path / "scene.spz"
    spz.write_bytes(b"NGSP" + bytes(60))
    assert detect_format(spz) == "spz" and opened == [str(spz)]


def test_ply_header_longer_than_a_block_and_one_without_an_end(tmp_path):
    comments = "".join(f"comment {'x' * 100} {i}\n" for i in range(1000)).encode()  # ~100 KiB
    long_header = tmp_path / "long.ply"
    write_ply(random_scene(n=4), long_header)
    data = long_header.read_bytes()
    end = data.index(b"\n") + 1
    long_header.write_bytes(data[:end] + comments + data[end:])
    assert sniff.read_ply_header(str(long_header))["vertex"][:3] == ["x", "y", "z"]
    assert detect_format(long_header) == "ply"
    endless = tmp_path / "endless.ply"
    endless.write_bytes(b"ply\n" + comments * 11)
    with pytest.raises(PairGSError, match="no end_header in its first MiB"):
        detect_format(endless)
