"""The table of bad input through the CLI: each case's command, exit code, message and the
damage it does to its sandbox first (run by test_bad_cli_input.py)."""

import dataclasses
import json
import os
import shutil
import zipfile
from pathlib import Path
from typing import Callable, List, NamedTuple, Optional

import numpy as np
from colmap_files import write_model

from pairgs_ros.cache import SegmentationModel, cache_path, default_cache_dir
from pairgs_ros.io.discovery import discover
from pairgs_ros.io.scene import read_ply, write_ply
from pairgs_ros.params import PairGSParams

from fuzz.sandbox import DEEP, FEATURES, PLY, Work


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
    picture = np.asarray(Image.open(w.tmp / "empty.png"))
    assert picture.shape[0] == untinted.shape[0] + 18  # and its caption
    np.testing.assert_array_equal(picture[:untinted.shape[0]], untinted)


def _json_error_on_stdout(w: Work, out: str) -> None:
    assert set(json.loads(out)) == {"error"} and "no such file" in json.loads(out)["error"]


def _no_temp_files(w: Work, out: str) -> None:
    assert not (w.tmp / "cache").exists() or os.listdir(w.tmp / "cache") == []


# --------------------------------------------------------------------------- the table

CASES = [
    # argparse usage
    Case("usage-unknown-flag", ["build", "{scene}", "--bogus"], 2, "error", "unrecognized arguments: --bogus"),
    Case("usage-missing-argument", ["query", "{scene}"], 2, "error", "give a query TEXT or --queries FILE"),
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
