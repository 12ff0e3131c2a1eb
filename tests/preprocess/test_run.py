"""``pairgs preprocess`` end to end: tiny random SAM and OpenCLIP checkpoints on small images,
resuming, errors, the PLY-only path to a query, and scripted true masks to a correct query."""

import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from preprocess_models import ScriptedMasks

from pairgs_ros.cli import main
from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.camera import Camera
from pairgs_ros.io.cameras.cameras_json import write_cameras_json
from pairgs_ros.io.cameras.rigs import look_at
from pairgs_ros.io.features import read_language_features, read_meta
from pairgs_ros.preprocess.clip import OPENAI_MEAN, OPENAI_STD
from pairgs_ros.preprocess.run import PreprocessOptions, preprocess

SMALL = ["--points-per-side", "4", "--crop-layers", "0"]


def _models(tiny_sam, tiny_clip):
    return ["--sam-model", tiny_sam[0], "--sam-checkpoint", tiny_sam[1], "--clip-model", tiny_clip[0],
            "--clip-checkpoint", tiny_clip[1]]


@pytest.fixture
def photo_scene(tmp_path):
    """A scene folder with three 48 x 36 photos in images/ (and one without a camera) and cameras."""
    rng = np.random.default_rng(0)
    folder = tmp_path / "scene"
    (folder / "images").mkdir(parents=True)
    cameras = []
    for k, name in enumerate(["frame_a.jpg", "frame_b.jpg", "frame_c.jpg", "extra.jpg"]):
        image = np.full((36, 48, 3), 30, np.uint8)
        image[5 + k:20 + k, 8:30] = rng.integers(0, 255, 3)
        image[22:34, 30:46] = rng.integers(0, 255, 3)
        Image.fromarray(image).save(folder / "images" / name.replace(".jpg", ".png"))
        if name != "extra.jpg":
            cameras.append(Camera(world_to_camera=look_at((0, -3.0, 1.0 + k), (0, 0, 0)), fx=40, fy=40, cx=24,
                                  cy=18, width=48, height=36, name=name))
    write_cameras_json(cameras, folder / "cameras.json")
    return folder


def _preprocess(scene, models, *extra):
    return main(["preprocess", str(scene), *models, *SMALL, *extra])


def test_preprocess_writes_langsplat_features(photo_scene, tiny_sam, tiny_clip, capsys):
    assert _preprocess(photo_scene, _models(tiny_sam, tiny_clip), "--pred-iou-thresh", "0.5") == 0
    out, err = capsys.readouterr()
    assert "warning: " in err and "1 image(s) have no camera and are skipped (e.g. 'extra')" in err
    assert "3 images: 3 processed, 0 already done" in out and "seconds per image: mean" in out
    assert "masks per image (default/s/m/l)" in out
    folder = photo_scene / "language_features"
    assert sorted(os.listdir(folder)) == ["frame_a_f.npy", "frame_a_s.npy", "frame_b_f.npy", "frame_b_s.npy",
                                          "frame_c_f.npy", "frame_c_s.npy", "meta.json"]
    features = read_language_features(folder)  # validates shapes, dtypes and index ranges
    assert features.dim == 512
    for view in features.views:
        segments, rows = np.load(view.segments_path), np.load(view.features_path)
        assert segments.shape == (4, 36, 48) and segments.dtype == np.int32 and rows.dtype == np.float32
        np.testing.assert_allclose(np.linalg.norm(rows, axis=1), 1.0, atol=1e-5)
        starts = [np.unique(level[level >= 0]) for level in segments]
        flat = np.concatenate(starts)
        assert np.all(np.diff(flat) > 0)  # ids grow from level to level: default, s, m, l
    meta = read_meta(folder)
    assert meta["encoder"] == f"openclip:{tiny_clip[0]}/laion2b_s34b_b88k" and meta["dim"] == 512
    masks = meta["preprocess"]["masks"]
    assert masks["model"] == "sam:tiny" and masks["checkpoint"] == "tiny_sam.pth"
    assert masks["points_per_side"] == 4 and masks["pred_iou_thresh"] == 0.5 and masks["crop_layers"] == 0
    assert meta["preprocess"]["clip"]["checkpoint"] == "open_clip_pytorch_model.bin"


def test_an_interrupted_overwrite_never_mixes_settings(photo_scene, tiny_sam, tiny_clip, capsys, monkeypatch):
    import pairgs_ros.preprocess.run as run

    models = _models(tiny_sam, tiny_clip)
    assert _preprocess(photo_scene, models) == 0
    folder = photo_scene / "language_features"
    written, real_write = [], run.write_view

    def stop_after_one(*args):
        if written:
            raise KeyboardInterrupt
        written.append(real_write(*args))

    monkeypatch.setattr(run, "write_view", stop_after_one)
    assert _preprocess(photo_scene, models, "--points-per-side", "3", "--overwrite") == 130
    monkeypatch.undo()
    capsys.readouterr()
    with pytest.raises(PairGSError, match="2 of 3 views were not made by the preprocess run this file names "
                                          r"\(e.g. 'frame_b':"):
        read_language_features(folder)  # what a build reads
    assert _preprocess(photo_scene, models, "--points-per-side", "3") == 0  # resumed: the two old views redone
    assert "2 processed, 1 already done" in capsys.readouterr().out
    meta = read_meta(folder)
    assert set(meta["views"].values()) == {meta["provenance"]} and list(meta["runs"]) == [meta["provenance"]]
    assert "made with other preprocess settings" in _error(capsys, ["preprocess", str(photo_scene), *models, *SMALL])


def test_a_checkpoint_of_the_same_name_with_other_weights_is_refused(photo_scene, tiny_sam, tiny_clip, tmp_path,
                                                                     capsys):
    assert _preprocess(photo_scene, _models(tiny_sam, tiny_clip)) == 0
    capsys.readouterr()
    other = tmp_path / "other" / os.path.basename(tiny_clip[1])
    other.parent.mkdir()
    weights = torch.load(tiny_clip[1])
    torch.save({name: value + 1 for name, value in weights.items()}, other)
    models = _models(tiny_sam, (tiny_clip[0], str(other)))
    assert "3 of 3 views here were made with other preprocess settings" in _error(
        capsys, ["preprocess", str(photo_scene), *models, *SMALL])


def test_images_without_masks_get_empty_levels(photo_scene, tiny_sam, tiny_clip, capsys):
    # the tiny model predicts IoU 0.9 for every mask: none passes 0.95
    assert _preprocess(photo_scene, _models(tiny_sam, tiny_clip), "--pred-iou-thresh", "0.95") == 0
    out, err = capsys.readouterr()
    assert "masks per image (default/s/m/l): 0.0/0.0/0.0/0.0" in out
    assert "SAM kept no mask in every one of the 3 views; they add nothing to a build" in err
    view = read_language_features(photo_scene / "language_features").views[0]
    assert np.all(np.load(view.segments_path) == -1) and np.load(view.features_path).shape == (0, 512)


def test_rerun_skips_done_views_and_overwrite_redoes_them(photo_scene, tiny_sam, tiny_clip, capsys):
    models = _models(tiny_sam, tiny_clip)
    assert _preprocess(photo_scene, models, "--images", str(photo_scene / "images")) == 0
    folder = photo_scene / "language_features"
    first = np.load(folder / "frame_b_s.npy")
    capsys.readouterr()
    assert _preprocess(photo_scene, models) == 0
    assert "0 processed, 3 already done" in capsys.readouterr().out
    os.unlink(folder / "frame_b_f.npy")  # as an interrupted run leaves it
    assert _preprocess(photo_scene, models) == 0
    assert "1 processed, 2 already done" in capsys.readouterr().out
    np.testing.assert_array_equal(np.load(folder / "frame_b_s.npy"), first)  # deterministic
    assert _preprocess(photo_scene, models, "--points-per-side", "3") == 2  # other settings: refused
    *warned, err = capsys.readouterr().err.strip().splitlines()  # each command repeats its warnings
    assert err.startswith("error: ") and "--overwrite" in err and all(w.startswith("warning: ") for w in warned)
    np.save(folder / "stale_s.npy", first)
    np.save(folder / "stale_f.npy", np.zeros((100, 512), np.float32))
    assert _preprocess(photo_scene, models, "--points-per-side", "3", "--overwrite") == 0
    out, err = capsys.readouterr()
    assert "3 processed, 0 already done" in out and "removed 1 view(s) with no image" in err
    assert not (folder / "stale_s.npy").exists()
    assert read_meta(folder)["preprocess"]["masks"]["points_per_side"] == 3


def _error(capsys, argv):
    """The one error line of a failing command (warnings may come before it, nothing else)."""
    assert main(argv) == 2
    lines = capsys.readouterr().err.splitlines()
    assert [line for line in lines if not line.startswith("warning: ")] == lines[-1:], lines
    assert lines[-1].startswith("error: ")
    return lines[-1]


def test_one_line_errors(photo_scene, tiny_sam, tiny_clip, capsys, tmp_path):
    models = _models(tiny_sam, tiny_clip)
    scene = str(photo_scene)
    err = _error(capsys, ["preprocess", scene, "--clip-checkpoint", tiny_clip[1], "--clip-model", tiny_clip[0]])
    assert "--sam-checkpoint is required" in err and "sam_vit_h_4b8939.pth" in err
    err = _error(capsys, ["preprocess", scene, "--sam-model", "vit_b", "--sam-checkpoint", str(tmp_path / "no.pth"),
                          "--clip-checkpoint", tiny_clip[1]])
    assert "--sam-checkpoint: no such file" in err and "sam_vit_b_01ec64.pth" in err
    err = _error(capsys, ["preprocess", scene, "--sam-model", "tiny", "--sam-checkpoint", tiny_sam[1],
                          "--clip-checkpoint", str(tmp_path / "no.bin")])
    assert "--clip-checkpoint: no such file" in err and "open_clip_pytorch_model.bin" in err
    assert "laion/CLIP-ViT-B-16-laion2B-s34B-b88K" in err
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"\x00not a checkpoint" * 10)
    err = _error(capsys, ["preprocess", scene, "--sam-model", "tiny", "--sam-checkpoint", str(garbage),
                          "--clip-checkpoint", tiny_clip[1], "--clip-model", tiny_clip[0], *SMALL])
    assert "not a SAM tiny checkpoint" in err
    err = _error(capsys, ["preprocess", scene, "--sam-model", "vit_x", "--sam-checkpoint", tiny_sam[1],
                          "--clip-checkpoint", tiny_clip[1]])
    assert "--sam-model 'vit_x' is not one of" in err
    (photo_scene / "images" / "frame_b.png").write_bytes(b"broken")
    err = _error(capsys, ["preprocess", scene, *models, *SMALL])
    assert "frame_b.png: not a readable image" in err
    assert "no images" in _error(capsys, ["preprocess", scene, *models, "--images", str(tmp_path)])
    assert "does not exist" in _error(capsys, ["preprocess", scene, *models, "--images", str(tmp_path / "x")])
    assert "not both" in _error(capsys, ["preprocess", scene, *models, "--images", str(tmp_path),
                                         "--render-views", "2"])
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no splat file" in _error(capsys, ["preprocess", str(empty), *models, "--render-views", "2"])


def test_render_views_into_a_read_only_scene(real_data, tmp_path, tiny_sam, tiny_clip, capsys, monkeypatch):
    import pairgs_ros.preprocess.views

    scene = tmp_path / "donut"
    scene.mkdir()
    shutil.copy(real_data / "donut_fused.ply", scene / "point_cloud.ply")
    real_access = os.access  # the suite may run as root, for whom every folder is writable
    monkeypatch.setattr(pairgs_ros.preprocess.views.os, "access",
                        lambda path, mode: False if Path(path) == scene else real_access(path, mode))
    err = _error(capsys, ["preprocess", str(scene), "--render-views", "2", *_models(tiny_sam, tiny_clip)])
    assert f"{scene}: scene folder is not writable: --render-views writes renders/" in err
    assert sorted(os.listdir(scene)) == ["point_cloud.ply"]


def _splat_alone(tmp_path, seed=0):
    from conftest import random_scene

    from pairgs_ros.io.scene import write_ply

    scene = tmp_path / "splat"
    scene.mkdir(exist_ok=True)
    write_ply(random_scene(n=300, seed=seed), scene / "point_cloud.ply")
    return scene


def test_checkpoints_are_loaded_before_any_render_and_a_wrong_model_is_named(tmp_path, tiny_sam, tiny_clip, capsys,
                                                                             monkeypatch):
    from functools import partial

    import pairgs_ros.preprocess.masks
    from preprocess_models import build_tiny_sam

    # a second tiny model of another input size: the tiny checkpoint does not fit it
    monkeypatch.setitem(pairgs_ros.preprocess.masks._EXTRA_MODELS, "tiny32", (partial(build_tiny_sam, 32), "t.pth"))
    scene = _splat_alone(tmp_path)
    models = _models(("tiny32", tiny_sam[1]), tiny_clip)
    err = _error(capsys, ["preprocess", str(scene), "--render-views", "2", "--max-side", "32", *models, *SMALL])
    assert "tiny_sam.pth: --sam-checkpoint: checkpoint is tiny, not tiny32; pass --sam-model tiny" in err
    assert sorted(os.listdir(scene)) == ["point_cloud.ply"]  # no renders/, no cameras.json


def test_renders_are_reused_while_the_splat_file_and_cameras_are_unchanged(tmp_path, tiny_sam, tiny_clip, capsys):
    scene = _splat_alone(tmp_path)
    run = ["preprocess", str(scene), "--render-views", "2", "--max-side", "32", *_models(tiny_sam, tiny_clip), *SMALL]
    assert main(run) == 0
    assert "rendered 2 views" in capsys.readouterr().out
    pngs = sorted((scene / "renders").glob("*.png"))
    stamps = [png.stat().st_mtime_ns for png in pngs]
    assert main(run) == 0  # everything done: nothing rendered, nothing processed
    assert "2 images: 0 processed, 2 already done" in capsys.readouterr().out
    assert main(run + ["--overwrite"]) == 0
    out = capsys.readouterr().out
    assert "reused 2 rendered views" in out and "rendered 2" not in out and "2 processed" in out
    assert [png.stat().st_mtime_ns for png in pngs] == stamps
    _splat_alone(tmp_path, seed=1)  # other Gaussians: the views and their features are stale
    assert "2 of 2 views here were made with other preprocess settings" in _error(capsys, run)
    assert [png.stat().st_mtime_ns for png in pngs] == stamps  # refused before rendering
    assert main(run + ["--overwrite"]) == 0
    assert "rendered 2 views" in capsys.readouterr().out


def test_images_of_another_aspect_than_their_cameras_are_refused_before_sam(photo_scene, tiny_sam, tiny_clip,
                                                                           capsys):
    Image.new("RGB", (48, 48)).save(photo_scene / "images" / "frame_b.png")
    err = _error(capsys, ["preprocess", str(photo_scene), *_models(tiny_sam, tiny_clip), *SMALL])
    assert ("frame_b.png: image is 48x48, another aspect ratio than its camera 'frame_b.jpg' (48x36)") in err
    assert not (photo_scene / "language_features").exists()
    Image.new("RGB", (24, 18)).save(photo_scene / "images" / "frame_b.png")  # half size: the same view
    assert _preprocess(photo_scene, _models(tiny_sam, tiny_clip)) == 0


def test_build_without_features_says_to_run_preprocess(photo_scene, capsys):
    from conftest import random_scene

    from pairgs_ros.io.scene import write_ply

    write_ply(random_scene(n=50), photo_scene / "point_cloud.ply")
    err = _error(capsys, ["build", str(photo_scene)])
    assert "no language_features/ folder: make it with 'pairgs preprocess SCENE --sam-checkpoint" in err


def test_a_splat_file_alone_to_a_query(real_data, tmp_path, tiny_sam, tiny_clip, capsys, monkeypatch):
    """The README's path from a splat file alone: render views, segment them, build, query, with
    the default parameters, each step given nothing it was given before, with progress shown."""
    scene = tmp_path / "donut"
    scene.mkdir()
    shutil.copy(real_data / "donut_fused.ply", scene / "point_cloud.ply")
    started = time.perf_counter()
    monkeypatch.delenv("PAIRGS_CLIP_CHECKPOINT", raising=False)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # at a terminal
    assert main(["preprocess", str(scene), "--render-views", "4", "--max-side", "48", *_models(tiny_sam, tiny_clip),
                 *SMALL]) == 0
    out, err = capsys.readouterr()
    assert "rendered 4 views" in out and "render: 100%" in err and "preprocess: 100%" in err
    assert "no ground plane tells the up axis; rendering z-up views" in err
    assert sorted(os.listdir(scene / "renders")) == ["renders.json"] + [f"view_000{k}.png" for k in range(4)]
    assert (scene / "cameras.json").is_file()
    # the tiny model's masks are random blobs that barely overlap the donut's projection; the
    # contribution view check keeps some nodes of this trained capture with the default tau_iou
    # (the paper's pixel check, view_check=id-map, needs tau_iou=0.05 here)
    assert main(["build", str(scene)]) == 0
    out, err = capsys.readouterr()
    assert "45624 Gaussians, 4 views" in out and "build: stage IN" in err and "IN: rasterize views" in err
    # random CLIP weights match no text: the absent-object rule would rightly answer nothing;
    # the scene remembers the CLIP checkpoint its features were made with
    assert main(["query", str(scene), "a donut", "--json", "--keep-absent"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["nodes"] and answer["points"] > 0
    assert time.perf_counter() - started < 60
    _node_answers(scene, tiny_clip, "a donut", answer["points"], ["-p", "reject_absent:=false"])


def _node_answers(scene, clip, text, points, ros_args):
    """pairgs_node in a child process (the tiny OpenCLIP registered there first) answers ``text``
    on ``scene`` with ``points`` points, from the model the CLI built."""
    from node_process import client_and_node

    model, checkpoint = clip
    config = os.path.join(os.path.dirname(checkpoint), f"{model}.json")
    code = ("import sys, open_clip; open_clip.add_model_config(sys.argv[1]); "
            "from pairgs_ros.ros.node import main; sys.exit(main(sys.argv[1:]))")
    with client_and_node("-p", f"scene_dir:={scene}", *ros_args,
                         command=[sys.executable, "-c", code, config]) as (client, _):
        ready = client.wait_ready(120)
        assert ready["cache_hit"] is True
        last, cloud, _ = client.ask(text, timeout=60)
        assert "error" not in last and last["points"] == points == len(cloud)


class CaptionByColour:
    """A stand-in CLIP for the toy: a mask crop's mean colour names the nearest toy object, whose
    caption embedding is the feature (so a crop that is not its mask's pixels gets a wrong one)."""

    input_size, device = 32, torch.device("cpu")

    def __init__(self, encoder):
        from pairgs_ros.synthetic.toy import TOY_CAPTIONS, TOY_OBJECTS

        names = list(dict.fromkeys(name for name, *_ in TOY_OBJECTS))
        self.colours = np.array([next(o[4] for o in TOY_OBJECTS if o[0] == name) for name in names])
        self.embeddings = encoder.encode([TOY_CAPTIONS[name][0] for name in names])
        self.name, self.dim, self.description = encoder.name, encoder.dim, {"model": "caption-by-colour"}

    def encode(self, crops):
        rgb = (crops * torch.tensor(OPENAI_STD).view(1, 3, 1, 1) + torch.tensor(OPENAI_MEAN).view(1, 3, 1, 1)).numpy()
        lit = rgb.sum(1) > 0.15
        mean = np.stack([rgb[b][:, lit[b]].mean(1) for b in range(len(rgb))])
        nearest = np.argmin(((mean[:, None] / mean.max(1)[:, None, None] - self.colours[None]
                              / self.colours.max(1)[None, :, None]) ** 2).sum(-1), axis=1)
        return self.embeddings[nearest]


def test_scripted_true_masks_build_and_answer_a_query(tmp_path, minilm):
    from pairgs_ros.synthetic.toy import make_toy_scene, toy_masks, write_toy_scene
    from pairgs_ros.pipeline import build
    from pairgs_ros.query import QueryEngine

    toy = make_toy_scene(n_gaussians=8000, n_views=12, width=160, height=120, seed=1)
    folder = tmp_path / "toy"
    write_toy_scene(toy, folder)  # Gaussians and cameras, no features
    cameras = (folder / "cameras.json").read_text()
    labels = {camera.name: label_map for camera, (label_map, _) in zip(toy.cameras, toy_masks(toy))}
    report = preprocess(folder, PreprocessOptions(render_views=12, max_side=120), masks=ScriptedMasks(labels),
                        encoder=CaptionByColour(minilm), progress=False)
    assert report.rendered == 12 and len(report.processed) == 12
    assert (folder / "cameras.json").read_text() == cameras  # the scene's own cameras, kept
    assert read_meta(folder / "language_features")["encoder"] == minilm.name
    model = build(folder, cache_dir=str(tmp_path / "cache"), progress=False)
    engine = QueryEngine(model, minilm)
    for text, name in (("red ball", "red ball"), ("blue box", "blue box"), ("book", "book")):
        selected = engine.query(text).indices
        truth = np.isin(toy.labels, [k for k, n in enumerate(toy.names) if n == name])
        precision = truth[selected].mean()
        assert len(selected) > 50 and precision > 0.8, f"{text}: {len(selected)} selected, precision {precision:.2f}"
