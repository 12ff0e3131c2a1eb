"""Bad input of every kind seen so far, through the CLI (in process and as a real process) and the
node: each ends in its exit code or status, exactly one message line (``error:`` / ``warning:``)
and no traceback; inputs that used to be silently wrong now say so.

Kinds tested elsewhere and not repeated here: damaged splat files of each format
(tests/io/formats/, tests/io/test_scene.py), bad COLMAP / cameras.json / transforms.json fields
(tests/io/cameras/), mismatched feature files
(tests/io/test_features.py), bad queries to a running node (tests/ros/test_node.py) and bad node
configurations, signals and kill -9 (tests/ros/test_faults.py).
"""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from functools import cached_property
from pathlib import Path
from typing import Callable, List, NamedTuple, Optional

import numpy as np
import pytest
from colmap_files import write_model
from conftest import ROOT
from node_process import client_and_node, new_domain, start_node

from pairgs_ros.cache import SegmentationModel, cache_path, default_cache_dir
from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.discovery import discover
from pairgs_ros.io.scene import read_ply, write_ply
from pairgs_ros.params import PairGSParams

PLY = "point_cloud/iteration_0/point_cloud.ply"
FEATURES = "language_features"
DEEP = "[" * 100_000  # beyond any JSON parser's recursion limit


@pytest.fixture(scope="module")
def fuzz_scene(tmp_path_factory, minilm):
    """A small toy scene (3000 Gaussians, 8 views of 64×48) and the bytes of its built model."""
    from pairgs_ros.synthetic.toy import make_toy_scene, write_toy_scene
    from pairgs_ros.pipeline import build

    folder = tmp_path_factory.mktemp("fuzz") / "scene"
    write_toy_scene(make_toy_scene(n_gaussians=3000, n_views=8, width=64, height=48, seed=0), folder, encoder=minilm)
    model = build(folder, PairGSParams(), cache_dir=str(tmp_path_factory.mktemp("fuzz_cache")), progress=False)
    return folder, Path(model.info["cache"]).read_bytes()


class Work:
    """One case's sandbox: a fresh copy of the fuzz scene (made on first use) and its model."""

    def __init__(self, fuzz_scene, tmp_path: Path, monkeypatch):
        self.source, self.model_bytes = fuzz_scene
        self.tmp, self.monkeypatch = tmp_path, monkeypatch

    @cached_property
    def scene(self) -> Path:
        shutil.copytree(self.source, self.tmp / "scene", ignore=shutil.ignore_patterns(".pairgs_cache"))
        return self.tmp / "scene"

    def model(self) -> Path:
        """The built model, where this copy's default cache folder expects it."""
        files = discover(self.scene)
        path = Path(cache_path(default_cache_dir(files), files, PairGSParams()))
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(self.model_bytes)
        return path

    def views(self, suffix: str) -> List[Path]:
        return sorted((self.scene / FEATURES).glob(f"*{suffix}"))

    def cameras(self) -> list:
        return json.loads((self.scene / "cameras.json").read_text())

    def write(self, relative: str, text: str) -> Path:
        path = self.scene / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        return path


class Case(NamedTuple):
    id: str
    argv: List[str]  # "{scene}" and "{tmp}" stand for the sandbox's paths
    rc: int
    kind: str  # "error" or "warning": the one line on stderr
    text: str  # part of that line
    prepare: Optional[Callable[[Work], object]] = None  # damages the sandbox first
    check: Optional[Callable[[Work, str], None]] = None  # more checks, given stdout

    def command(self, work: "Work") -> List[str]:
        return [arg.replace("{scene}", str(work.scene)).replace("{tmp}", str(work.tmp)) for arg in self.argv]


# --------------------------------------------------------------------------- damage helpers


def _flip(path: Path, offset: int, bit: int = 0x10) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= bit
    path.write_bytes(bytes(data))


def _member_data(path: Path, name: str) -> int:
    """Offset of the first byte of a zip member's data (after its local header)."""
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(name)
    header = path.read_bytes()[info.header_offset:info.header_offset + 30]
    return info.header_offset + 30 + int.from_bytes(header[26:28], "little") + int.from_bytes(header[28:30], "little")


def _damaged_model(w: Work, how: str) -> Path:
    path = w.model()
    data = path.read_bytes()
    if how == "truncated":  # an interrupted copy
        path.write_bytes(data[: len(data) // 2])
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "garbage":
        path.write_bytes(b"\x00garbage" * 50)
    elif how == "array":  # a bit flipped inside an array's values
        _flip(path, _member_data(path, "node_features.npy") + 300)
    elif how == "npy header":  # inside the .npy header of the metadata
        _flip(path, _member_data(path, "model_meta.npy") + 20)
    elif how == "directory":  # inside a file name of the zip's central directory
        _flip(path, data.index(b"PK\x01\x02") + 47)
    elif how == "end record":  # the end-of-central-directory record
        _flip(path, len(data) - 10, 0x01)
    elif how == "objects":  # a whole .npz that holds a pickled object array
        np.save(w.tmp / "objects.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
        with zipfile.ZipFile(path, "w") as archive:
            archive.write(w.tmp / "objects.npy", "model_meta.npy")
    elif how == "folder":
        path.unlink()
        path.mkdir()
    return path


def _truncate(path: Path, size: int) -> None:
    path.write_bytes(path.read_bytes()[:size])


def _damage(how: str) -> Callable[[Work], Path]:
    return lambda w: _damaged_model(w, how)


def _a_file(w: Work) -> None:
    (w.tmp / "a_file").write_text("x")


def _edit_npy(path: Path, edit: Callable[[np.ndarray], np.ndarray]) -> None:
    np.save(path, edit(np.load(path)))


def _set_rows(path: Path, rows, value: float) -> None:
    def edit(table):
        table = table.copy()
        table[rows] = value
        return table
    _edit_npy(path, edit)


def _scene_with(w: Work, **changes) -> Path:
    scene = read_ply(w.scene / PLY)
    write_ply(dataclasses.replace(scene, **changes), w.scene / PLY)
    return w.scene


def _huge_scales(w: Work) -> Path:
    log_scales = read_ply(w.scene / PLY).log_scales.copy()
    log_scales[:5] = 100.0  # e^100 overflows float32
    return _scene_with(w, log_scales=log_scales)


def _linear_scales(w: Work) -> Path:
    return _scene_with(w, log_scales=np.exp(read_ply(w.scene / PLY).log_scales))  # a writer that forgot the log


def _no_mask_at_level_0(w: Work) -> None:
    def edit(segments):
        segments = segments.copy()
        segments[0] = -1
        return segments
    _edit_npy(w.views("_s.npy")[0], edit)


def _duplicate_cameras(w: Work) -> Path:
    cameras = w.cameras()
    cameras += [dict(camera, id=len(cameras) + i) for i, camera in enumerate(cameras[:3])]
    return w.write("cameras.json", json.dumps(cameras))


def _fx_inf(w: Work) -> Path:
    cameras = w.cameras()
    cameras[2]["fx"] = float("inf")
    return w.write("cameras.json", json.dumps(cameras))  # json writes Infinity, as some tools do


def _transforms(w: Work, names) -> Path:
    pose = np.eye(4)
    pose[2, 3] = 3.0
    frames = [{"file_path": name, "transform_matrix": pose.tolist()} for name in names]
    meta = {"camera_model": "OPENCV", "fl_x": 60.0, "fl_y": 60.0, "cx": 32.0, "cy": 24.0, "w": 64, "h": 48,
            "frames": frames}
    return w.write("other/transforms.json", json.dumps(meta))


def _colmap_with_repeated_name(w: Work) -> Path:
    folder = w.tmp / "sparse" / "0"
    images = [(i + 1, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 3.0 + i], 1, name)
              for i, name in enumerate(["a.png", "b.png", "a.png"])]
    write_model(folder, [(1, "PINHOLE", 64, 48, [60.0, 60.0, 32.0, 24.0])], images)
    return folder


def _benchmark_with_deep_queries(w: Work) -> Path:
    folder = w.tmp / "bench"
    shutil.copytree(w.scene, folder)
    (folder / "gt").mkdir()
    n = len(read_ply(folder / PLY))
    np.savez(folder / "gt" / "gaussians.npz", entity=np.zeros(n, np.int32), object=np.zeros(n, np.int32),
             noise=np.zeros(n, bool))
    (folder / "gt" / "entities.json").write_text("[]")
    (folder / "queries.json").write_text(DEEP)
    return folder


def _sog_with_deep_meta(w: Work) -> Path:
    path = w.tmp / "deep.sog"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("meta.json", '{"means": ' + DEEP)
    return path


def _interrupt_while_saving(w: Work) -> None:
    """Ctrl-C while the model file is half written: np.savez writes part of it, then raises."""
    def interrupted(file, *args, **kwargs):
        Path(file).write_bytes(b"PK\x03\x04 half a model")
        raise KeyboardInterrupt

    w.monkeypatch.setattr(np, "savez", interrupted)


def _cache_not_writable(w: Work) -> None:
    # The suite may run as root, for whom every folder is writable: the check is what is tested.
    import pairgs_ros.cache

    real_access = os.access
    folder = w.tmp / "cache"
    folder.mkdir()
    w.monkeypatch.setattr(pairgs_ros.cache.os, "access",
                          lambda path, mode: False if Path(path) == folder else real_access(path, mode))


def _no_node_feature(w: Work) -> None:
    """No node passes the view check: refine answers every node invalid."""
    import pairgs_ros.refine

    real_refine = pairgs_ros.refine.refine

    def nothing_valid(*args, **kwargs):
        result = real_refine(*args, **kwargs)
        return dataclasses.replace(result, valid=np.zeros_like(result.valid))

    w.monkeypatch.setattr(pairgs_ros.refine, "refine", nothing_valid)  # the pipeline imports it when building


# --------------------------------------------------------------------------- checks


def _nothing_written(w: Work, out: str) -> None:
    assert not (w.scene / ".pairgs_cache").exists() and not (w.tmp / "cache").exists(), "a build started"


def _rebuilt(w: Work, out: str) -> None:
    assert out.count("total") == 1, "timings printed more than once"
    files = discover(w.scene)
    SegmentationModel.load(cache_path(default_cache_dir(files), files, PairGSParams()))  # whole again


def _timings_once(w: Work, out: str) -> None:
    assert out.count("total") == 1 and "tree nodes" in out, out


def _empty_outputs(w: Work, out: str) -> None:
    from PIL import Image

    from pairgs_ros.io.cameras.reader import read_cameras
    from pairgs_ros.raster import overlay, render

    assert "target: 0 Gaussians" in out and "nothing selected" in out
    assert len(read_ply(w.tmp / "empty.ply")) == 0  # a valid PLY of 0 vertices
    scene, camera = read_ply(w.scene / PLY), read_cameras(w.scene / "cameras.json")[0]
    rgb, alpha = render(scene, camera)
    untinted = np.clip(np.round(overlay(rgb, alpha, np.zeros_like(alpha)) * 255), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(np.asarray(Image.open(w.tmp / "empty.png")), untinted)


def _json_error_on_stdout(w: Work, out: str) -> None:
    assert set(json.loads(out)) == {"error"} and "no such file" in json.loads(out)["error"]


def _no_temp_files(w: Work, out: str) -> None:
    assert not (w.tmp / "cache").exists() or os.listdir(w.tmp / "cache") == []


# --------------------------------------------------------------------------- the table

CASES = [
    # argparse usage
    Case("usage-unknown-flag", ["build", "{scene}", "--bogus"], 2, "error", "unrecognized arguments: --bogus"),
    Case("usage-missing-argument", ["query", "{scene}"], 2, "error", "required: text"),
    Case("usage-no-command", [], 2, "error", "required: COMMAND"),
    Case("usage-bad-choice", ["build", "{scene}", "--level", "7"], 2, "error", "invalid choice: 7"),
    # typed parameters: refused before any work
    Case("param-word-for-int", ["build", "{scene}", "--param", "k=ten"], 2, "error",
         "parameter k='ten': expected an integer", check=_nothing_written),
    Case("param-float-for-int", ["build", "{scene}", "--param", "k=1.5"], 2, "error",
         "parameter k=1.5: expected an integer", check=_nothing_written),
    Case("param-out-of-range", ["build", "{scene}", "--param", "k=0"], 2, "error", "k=0: expected an integer >= 1",
         check=_nothing_written),
    Case("param-without-value", ["build", "{scene}", "--param", "k"], 2, "error", "expected NAME=VALUE"),
    Case("param-unknown", ["build", "{scene}", "--param", "nope=1"], 2, "error", "unknown PairGS parameter(s): nope"),
    Case("param-nan", ["build", "{scene}", "--param", "rho_min=NaN"], 2, "error",
         "rho_min=nan: expected a finite number"),
    Case("param-json-true-as-number", ["build", "{scene}", "--param", "theta_min=true"], 2, "error",
         "theta_min=True: expected a number"),
    Case("param-not-a-boolean", ["build", "{scene}", "--param", "use_contribution=maybe"], 2, "error",
         "expected true or false"),
    Case("param-deeply-nested", ["build", "{scene}", "--param", "k=" + DEEP], 2, "error", "expected an integer",
         check=_nothing_written),
    # numeric flags
    Case("min-score-nan", ["query", "{scene}", "x", "--min-score", "nan"], 2, "error",
         "--min-score: nan: expected a finite number"),
    Case("margin-negative", ["query", "{scene}", "x", "--margin", "-5"], 2, "error",
         "--margin: -5: expected a number in [0, 2]"),
    Case("margin-not-a-number", ["query", "{scene}", "x", "--margin", "abc"], 2, "error",
         "--margin: 'abc' is not a number"),
    Case("voxel-nan", ["query", "{scene}", "x", "--voxel", "nan"], 2, "error",
         "target_voxel=nan: expected a finite number"),
    Case("outlier-k-fraction", ["query", "{scene}", "x", "--outlier-k", "1.5"], 2, "error",
         "--outlier-k: invalid int value: '1.5'"),
    Case("lifecycle-timeout-nan", ["lifecycle", "get", "--timeout", "nan"], 2, "error",
         "--timeout: nan: expected a finite number"),
    # queries (checked before the model is loaded)
    Case("query-blank", ["query", "{scene}", "   "], 2, "error", "query is empty"),
    Case("query-surrogates", ["query", "{scene}", "red \udcff ball"], 2, "error", "not valid UTF-8"),
    Case("query-too-long", ["query", "{scene}", "x" * 5000], 2, "error", "longer than 4096 bytes"),
    Case("query-json-true-min-score", ["query", "{scene}", '{"text": "red ball", "min_score": true}'], 2, "error",
         "min_score must be a finite number, got True"),
    Case("query-json-nan", ["query", "{scene}", '{"text": "red ball", "min_score": NaN}'], 2, "error", "holds NaN"),
    Case("query-json-deep", ["query", "{scene}", '{"text": "a", "mode": ' + "[" * 2000], 2, "error",
         "nested too deeply"),
    Case("query-json-unknown-field", ["query", "{scene}", '{"text": "a", "colour": "red"}'], 2, "error",
         "unknown JSON query field(s): colour"),
    Case("query-empty-selection-out-png",
         ["query", "{scene}", "a purple elephant", "--out", "{tmp}/empty.ply", "--png", "{tmp}/empty.png"], 0,
         "warning", "empty target for 'a purple elephant'", Work.model, _empty_outputs),
    # the model cache: build rebuilds with a warning, query and tree say how to rebuild
    Case("cache-truncated-build", ["build", "{scene}"], 0, "warning",
         "unreadable model cache, rebuilding it: not a readable .npz file (BadZipFile", _damage("truncated"), _rebuilt),
    Case("cache-truncated-query", ["query", "{scene}", "red ball"], 2, "error",
         "unreadable model cache (run 'pairgs build' to rebuild it)", _damage("truncated")),
    Case("cache-truncated-tree", ["tree", "{scene}"], 2, "error",
         "unreadable model cache (run 'pairgs build' to rebuild it)", _damage("truncated")),
    Case("cache-bit-flip-in-array-build", ["build", "{scene}"], 0, "warning",
         "Bad CRC-32 for file 'node_features.npy'", _damage("array"), _rebuilt),
    Case("cache-bit-flip-in-npy-header-query", ["query", "{scene}", "red ball"], 2, "error",
         "Bad CRC-32 for file 'model_meta.npy'", _damage("npy header")),
    Case("cache-bit-flip-in-directory-tree", ["tree", "{scene}"], 2, "error", "not a readable .npz file (BadZipFile",
         _damage("directory")),
    Case("cache-bit-flip-in-end-record-query", ["query", "{scene}", "red ball"], 2, "error",
         "not a readable .npz file (BadZipFile", _damage("end record")),
    Case("cache-zero-length-build", ["build", "{scene}"], 0, "warning", "unreadable model cache, rebuilding it",
         _damage("empty"), _rebuilt),
    Case("cache-zero-length-query", ["query", "{scene}", "red ball"], 2, "error", "unreadable model cache",
         _damage("empty")),
    Case("cache-garbage-build", ["build", "{scene}"], 0, "warning", "not a readable .npz file", _damage("garbage"),
         _rebuilt),
    Case("cache-pickled-objects-build", ["build", "{scene}"], 0, "warning",
         "model_meta.npy holds Python objects, not numbers", _damage("objects"), _rebuilt),
    Case("cache-is-a-folder-build", ["build", "{scene}"], 2, "error", "a folder is where the model file belongs",
         _damage("folder")),
    Case("cache-is-a-folder-query", ["query", "{scene}", "red ball"], 2, "error",
         "a folder is where the model file belongs", _damage("folder")),
    # the cache folder: one line before any work
    Case("cache-dir-is-a-file-build", ["build", "{scene}", "--cache-dir", "{tmp}/a_file"], 2, "error",
         "is a file, not a cache folder", _a_file),
    Case("cache-dir-is-a-file-query", ["query", "{scene}", "red ball", "--cache-dir", "{tmp}/a_file"], 2, "error",
         "is a file, not a cache folder", _a_file),
    Case("cache-dir-is-a-file-tree", ["tree", "{scene}", "--cache-dir", "{tmp}/a_file"], 2, "error",
         "is a file, not a cache folder", _a_file),
    Case("cache-dir-under-a-file-query", ["query", "{scene}", "red ball", "--cache-dir", "{tmp}/a_file/models"], 2,
         "error", "cache folder cannot be created", _a_file),
    Case("cache-dir-not-writable-build", ["build", "{scene}", "--cache-dir", "{tmp}/cache"], 2, "error",
         "cache folder is not writable", _cache_not_writable),
    # the scene folder and its files
    Case("scene-is-a-file", ["build", "{tmp}/a_file"], 2, "error", "is a file, not a scene folder", _a_file),
    Case("scene-missing", ["query", "{tmp}/nowhere", "red ball"], 2, "error", "scene folder does not exist"),
    Case("ply-truncated", ["inspect", f"{{scene}}/{PLY}"], 2, "error", "not a readable PLY file",
         lambda w: _truncate(w.scene / PLY, 2000)),
    Case("ply-zero-gaussians-build", ["build", "{scene}"], 2, "error", "holds 0 Gaussians: nothing to segment",
         lambda w: write_ply(read_ply(w.scene / PLY).subset(np.zeros(0, np.int64)), w.scene / PLY), _nothing_written),
    Case("segments-not-npy", ["build", "{scene}"], 2, "error", "view_0000_s.npy: not a .npy file",
         lambda w: w.views("_s.npy")[0].write_text("hello")),
    Case("segments-python-objects", ["build", "{scene}"], 2, "error", "holds Python objects",
         lambda w: np.save(w.views("_s.npy")[0], np.array([{"a": 1}], dtype=object), allow_pickle=True)),
    Case("features-nan-row", ["build", "{scene}"], 2, "error", "view_0001_f.npy: feature row 2 holds NaN or inf",
         lambda w: _set_rows(w.views("_f.npy")[1], [2], np.nan)),
    Case("features-inf-row", ["build", "{scene}"], 2, "error", "view_0000_f.npy: feature row 0 holds NaN or inf",
         lambda w: _set_rows(w.views("_f.npy")[0], [0], np.inf)),
    Case("features-all-zero", ["build", "{scene}"], 2, "error",
         "has an all-zero feature: the features carry no meaning",
         lambda w: [_set_rows(path, slice(None), 0.0) for path in w.views("_f.npy")], _nothing_written),
    Case("features-some-zero-build", ["build", "{scene}", "--no-cache"], 0, "warning",
         "masks at level default have an all-zero feature (1 of 8 views",
         lambda w: _set_rows(w.views("_f.npy")[0], [0], 0.0), _timings_once),
    Case("masks-other-aspect-ratio", ["build", "{scene}"], 2, "error",
         "view_0000_s.npy: mask map 64x24 has another aspect ratio than camera 'view_0000' (64x48)",
         lambda w: _edit_npy(w.views("_s.npy")[0], lambda segments: segments[:, :24])),
    Case("view-without-masks-full", ["build", "{scene}", "--no-cache"], 0, "warning",
         "1 of 8 views have no mask at level default", _no_mask_at_level_0, _timings_once),
    Case("view-without-masks-fast", ["build", "{scene}", "--no-cache", "--variant", "fast"], 0, "warning",
         "1 of 8 views have no mask at level default", _no_mask_at_level_0, _timings_once),
    Case("cameras-fx-inf", ["build", "{scene}"], 2, "error", "camera 'view_0002': focal length fx is not finite",
         _fx_inf),
    Case("cameras-json-repeated-names", ["build", "{scene}", "--no-cache"], 0, "warning",
         "3 of 11 cameras repeat the image name of an earlier one", _duplicate_cameras, _timings_once),
    Case("transforms-json-repeated-names", ["inspect", "{scene}/other/transforms.json"], 0, "warning",
         "1 of 3 cameras repeat the image name", lambda w: _transforms(w, ["a.png", "b.png", "a.png"])),
    Case("colmap-repeated-names", ["inspect", "{tmp}/sparse/0"], 0, "warning", "1 of 3 cameras repeat the image name",
         _colmap_with_repeated_name),
    # deeply nested JSON in each JSON input
    Case("cameras-json-deep", ["build", "{scene}"], 2, "error", "cameras.json: JSON nested too deeply",
         lambda w: w.write("cameras.json", DEEP)),
    Case("meta-json-deep", ["build", "{scene}"], 2, "error", "meta.json: JSON nested too deeply",
         lambda w: w.write(f"{FEATURES}/meta.json", DEEP)),
    Case("transforms-json-deep", ["inspect", "{scene}/other/transforms.json"], 2, "error",
         "transforms.json: JSON nested too deeply", lambda w: w.write("other/transforms.json", '{"frames": ' + DEEP)),
    Case("sog-meta-json-deep", ["inspect", "{tmp}/deep.sog"], 2, "error", "meta.json is JSON nested too deeply",
         _sog_with_deep_meta),
    Case("queries-json-deep", ["eval", "{tmp}/bench", "--out", "{tmp}/out"], 2, "error",
         "queries.json: JSON nested too deeply", _benchmark_with_deep_queries),
    Case("synth-options-deep", ["synth", "{tmp}/synth", "--options", "{scene}/options.json"], 2, "error",
         "options.json: not valid JSON", lambda w: w.write("options.json", DEEP)),
    # values a build used to take silently
    Case("log-scale-100", ["build", "{scene}", "--no-cache"], 0, "warning",
         "5 of 3000 Gaussians have a log-scale beyond ±20; clipped", _huge_scales, _timings_once),
    Case("scales-stored-linear", ["build", "{scene}", "--no-cache"], 2, "error", "the build yields no tree node",
         _linear_scales),
    Case("no-node-with-a-feature", ["build", "{scene}", "--no-cache"], 2, "error",
         "the build yields no node with a feature", _no_node_feature),
    # reporting
    Case("inspect-json-failure", ["inspect", "{tmp}/missing.ply", "--json"], 2, "error", "no such file",
         check=_json_error_on_stdout),
    Case("interrupted-while-saving", ["build", "{scene}", "--cache-dir", "{tmp}/cache"], 130, "error", "interrupted",
         _interrupt_while_saving, _no_temp_files),
]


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


# --------------------------------------------------------------------------- real processes


def _cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "pairgs_ros.cli", *args], capture_output=True, cwd=ROOT,
                          timeout=120, **kwargs)


def _one_line(stderr: bytes, kind: str, text: bytes) -> None:
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(kind.encode() + b": ") and text in lines[0], stderr
    assert b"Traceback" not in stderr


def test_process_usage_error():
    result = _cli("query")
    assert result.returncode == 2 and result.stdout == b""
    _one_line(result.stderr, "error", b"the following arguments are required: scene, text")


@pytest.mark.parametrize("where", ["query", "scene path"])
def test_process_non_utf8_arguments(fuzz_scene, tmp_path, where):
    folder, _ = fuzz_scene
    args = [os.fsencode(folder), b"red \xff ball"] if where == "query" else [os.fsencode(tmp_path) + b"/\xff", b"red"]
    result = _cli("query", *args)
    assert result.returncode == 2 and result.stdout == b""
    expected = b"not valid UTF-8" if where == "query" else b"\\udcff: scene folder does not exist"
    _one_line(result.stderr, "error", expected)


def test_process_ctrl_c_mid_build_exits_130_and_leaves_nothing(fuzz_scene, tmp_path):
    """SIGINT to `pairgs build` of a scene whose views are repeated (a build of several seconds)."""
    source, _ = fuzz_scene
    folder = tmp_path / "slow"
    shutil.copytree(source, folder, ignore=shutil.ignore_patterns(".pairgs_cache"))
    cameras = json.loads((folder / "cameras.json").read_text())
    repeated = []
    for copy in range(600):  # a stage IN of several seconds: the interrupt lands inside it
        for camera in cameras:
            repeated.append(dict(camera, id=len(repeated), img_name=f"{camera['img_name']}_{copy}"))
            for suffix in ("_f.npy", "_s.npy"):
                os.link(folder / FEATURES / f"{camera['img_name']}{suffix}",
                        folder / FEATURES / f"{camera['img_name']}_{copy}{suffix}")
    (folder / "cameras.json").write_text(json.dumps(repeated + cameras))
    cache = tmp_path / "cache"
    # SIGINT as at a terminal even when the test runner was started in the background, where the
    # shell leaves it ignored (and Python then installs no KeyboardInterrupt handler).
    child = subprocess.Popen([sys.executable, "-m", "pairgs_ros.cli", "build", str(folder), "--cache-dir", str(cache)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Stage IN over the repeated views takes several seconds even on a fast machine; an interrupt
    # that lands earlier (during the imports) must end the same way.
    time.sleep(2.5)
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=60)
    # 130, or killed by SIGINT itself (a shell reports 130 for both): CPython ends that way when
    # the interrupt landed in code an extension module ran during the imports, even though
    # pairgs caught it and said so.
    assert child.returncode in (130, -signal.SIGINT) and out == b"", (out, err)
    messages = err
    _one_line(messages, "error", b"interrupted")
    assert not cache.exists() or os.listdir(cache) == []


# --------------------------------------------------------------------------- the node


def _node_output_lines(output: str) -> List[str]:
    return [line for line in output.splitlines() if "error" in line.lower() or "warn" in line.lower()]


@pytest.mark.parametrize("args, message", [
    (["-p", "scene_dir:={file}"], "is a file, not a scene folder"),
    (["-p", "scene_dir:={folder}", "-p", "k:=ten"], "parameter k='ten': expected an integer"),
    (["-p", "scene_dir:={folder}", "-p", "rho_min:=2.0"], "parameter rho_min=2.0: expected a number in [0, 1]"),
    (["-p", "scene_dir:={folder}", "-p", "min_score:=nan"], "parameter min_score=nan: expected a finite number"),
], ids=["scene-dir-is-a-file", "k-word", "rho-min-out-of-range", "min-score-nan"])
def test_node_start_up_errors_exit_2_before_spinning(fuzz_scene, tmp_path, args, message):
    folder, _ = fuzz_scene
    (tmp_path / "a_file").write_text("x")
    node = start_node(new_domain(), *[a.format(folder=folder, file=tmp_path / "a_file") for a in args])
    output, _ = node.communicate(timeout=60)
    assert node.returncode == 2 and "Traceback" not in output, output
    lines = _node_output_lines(output)
    assert len(lines) == 1 and message in lines[0], output


@pytest.fixture(scope="module")
def ready_node(fuzz_scene, tmp_path_factory):
    """pairgs_node on the fuzz scene, ready from its cached model."""
    work = Work(fuzz_scene, tmp_path_factory.mktemp("node"), None)
    work.model()
    with client_and_node("-p", f"scene_dir:={work.scene}") as (client, node):
        client.wait_ready(120)
        yield client, node


@pytest.mark.parametrize("query, message", [
    ({"text": "red ball", "min_score": True}, "min_score must be a finite number, got True"),
    ('{"text": "red ball", "min_score": NaN}', "holds NaN"),
    ('{"text": "a", "mode": ' + "[" * 2000, "nested too deeply"),
    ({"text": "a", "colour": "red"}, "unknown JSON query field(s): colour"),
    ({"text": 5}, '"text" string'),
], ids=["json-true-min-score", "json-nan", "json-deep", "json-unknown-field", "json-text-not-a-string"])
def test_node_bad_queries_error_in_status(ready_node, query, message):
    client, node = ready_node
    last, points, _ = client.ask(query)
    assert message in last["error"] and "\n" not in last["error"] and len(points) == 0
    assert node.poll() is None and client.status["state"] == "ready"


def test_node_cache_dir_that_is_a_file_errors_in_status_and_stays_up(fuzz_scene, tmp_path):
    folder, _ = fuzz_scene
    (tmp_path / "a_file").write_text("x")
    with client_and_node("-p", f"scene_dir:={folder}", "-p", f"cache_dir:={tmp_path / 'a_file'}") as (client, node):
        status = client.wait_state(("error",), 60)
        assert "is a file, not a cache folder" in status["message"] and "\n" not in status["message"]
        last, points, _ = client.ask("red ball")
        assert "is a file, not a cache folder" in last["error"] and node.poll() is None
