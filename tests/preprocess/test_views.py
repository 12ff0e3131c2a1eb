"""The images preprocessing reads: found on disk (--images, images/, cfg_args), matched to the
cameras by stem, loaded and scaled; or rendered from the Gaussians."""

import json
import os

import numpy as np
import pytest
from conftest import random_scene
from PIL import Image

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.camera import Camera
from pairgs_ros.io.cameras.cameras_json import read_cameras_json, write_cameras_json
from pairgs_ros.io.cameras.rigs import look_at
from pairgs_ros.io.discovery import discover
from pairgs_ros.io.scene import GaussianScene, write_ply
from pairgs_ros.preprocess.views import (
    ImageFile,
    axis_vector,
    check_images,
    guess_up,
    list_images,
    load_image,
    match_images,
    orbit_around,
    plan_renders,
    read_cfg_args,
    render_views,
    scene_image_folder,
)

CFG_ARGS = ("Namespace(data_device='cuda', eval=False, images='{images}', model_path='./output/x', "
            "resolution=-1, sh_degree=3, source_path='{source}', white_background=False)")


def _png(path, size=(20, 10), color=(10, 20, 30), mode="RGB"):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    Image.new(mode, size, color).save(path)


def test_list_images_sorted_by_name_with_stems(tmp_path):
    for name in ("b.png", "a.JPG", "c.txt", "frame.001.png"):
        _png(tmp_path / name) if not name.endswith(".txt") else (tmp_path / name).write_text("x")
    images = list_images(str(tmp_path))
    assert [os.path.basename(i.path) for i in images] == ["a.JPG", "b.png", "frame.001.png"]
    assert [i.stem for i in images] == ["a", "b", "frame.001"]  # as the feature reader names views


def test_list_images_errors(tmp_path):
    with pytest.raises(PairGSError, match="image folder does not exist"):
        list_images(str(tmp_path / "missing"))
    with pytest.raises(PairGSError, match="no images"):
        list_images(str(tmp_path))
    _png(tmp_path / "a.png")
    _png(tmp_path / "a.jpg")
    with pytest.raises(PairGSError, match="same stem 'a'"):
        list_images(str(tmp_path))


def test_unreadable_image_folder(tmp_path, monkeypatch):
    def denied(path):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(os, "listdir", denied)
    with pytest.raises(PairGSError, match="cannot read the image folder"):
        list_images(str(tmp_path))


def test_cfg_args_is_read_without_evaluating_it(tmp_path):
    (tmp_path / "cfg_args").write_text(CFG_ARGS.format(images="images", source="/data/garden"))
    fields = read_cfg_args(str(tmp_path / "cfg_args"))
    assert fields["source_path"] == "/data/garden" and fields["sh_degree"] == 3 and fields["eval"] is False
    marker = tmp_path / "evaluated"
    (tmp_path / "cfg_args").write_text(f"Namespace(source_path=__import__('os').mkdir('{marker}'), images='x')")
    assert read_cfg_args(str(tmp_path / "cfg_args")) == {"images": "x"} and not marker.exists()
    for text in ("print('hi')", "Namespace(", "dict(a=1)"):
        (tmp_path / "cfg_args").write_text(text)
        with pytest.raises(PairGSError, match="not a Namespace"):
            read_cfg_args(str(tmp_path / "cfg_args"))


def test_scene_image_folder(tmp_path):
    scene = tmp_path / "out"
    scene.mkdir()
    with pytest.raises(PairGSError, match="pass --images DIR"):
        scene_image_folder(discover(scene))
    source = tmp_path / "capture"
    _png(source / "images_2" / "a.png")
    (scene / "cfg_args").write_text(CFG_ARGS.format(images="images_2", source=source))
    assert scene_image_folder(discover(scene)) == str(source / "images_2")
    (scene / "cfg_args").write_text(CFG_ARGS.format(images="images", source="../capture"))
    with pytest.raises(PairGSError, match="is not a folder"):
        scene_image_folder(discover(scene))
    _png(source / "images" / "a.png")
    assert os.path.samefile(scene_image_folder(discover(scene)), source / "images")  # relative to the scene
    _png(scene / "images" / "a.png")
    assert scene_image_folder(discover(scene)) == str(scene / "images")  # its own images/ first


def _camera(name, width=20, height=10):
    return Camera(world_to_camera=np.eye(4), fx=10, fy=10, cx=width / 2, cy=height / 2, width=width,
                  height=height, name=name)


def test_match_images_by_stem_reports_both_sides():
    images = [ImageFile(f"/x/{s}.png", s) for s in ("a", "b", "c")]
    with pytest.warns(UserWarning) as caught:
        kept = match_images(images, [_camera("a.jpg"), _camera("c"), _camera("d.jpg")], "/x")
    assert [i.stem for i in kept] == ["a", "c"]
    messages = " | ".join(str(w.message) for w in caught)
    assert "1 image(s) have no camera" in messages and "1 camera(s) have no image (e.g. 'd.jpg')" in messages
    with pytest.raises(PairGSError, match="no image matches a camera"):
        match_images(images, [_camera("z")], "/x")


def test_load_image_scales_tall_images_and_converts_to_rgb(tmp_path):
    _png(tmp_path / "big.png", size=(300, 200), color=(1, 2, 3, 255), mode="RGBA")
    image = load_image(str(tmp_path / "big.png"), max_side=100)
    assert image.shape == (100, 150, 3) and image.dtype == np.uint8 and tuple(image[50, 75]) == (1, 2, 3)
    assert load_image(str(tmp_path / "big.png"), max_side=1080).shape == (200, 300, 3)
    (tmp_path / "bad.png").write_bytes(b"not a png at all")
    with pytest.raises(PairGSError, match="not a readable image"):
        check_images([ImageFile(str(tmp_path / "bad.png"), "bad")])
    with pytest.raises(PairGSError, match="not a readable image"):
        load_image(str(tmp_path / "bad.png"), 100)


def _blob_scene(centre, n=2000, seed=0):
    rng = np.random.default_rng(seed)
    means = np.asarray(centre) + rng.normal(0, [0.5, 0.3, 0.2], (n, 3))
    far = means.copy()[:20] + 100.0  # floaters far away, which the fit ignores
    means = np.concatenate([means, far])
    return GaussianScene.from_arrays(means, np.tile([1.0, 0, 0, 0], (len(means), 1)),
                                     np.full((len(means), 3), 0.03), np.full(len(means), 0.8),
                                     rng.uniform(0, 1, (len(means), 3)))


def test_orbit_cameras_frame_the_scene():
    scene = _blob_scene((3.0, -2.0, 1.0))
    cameras = orbit_around(scene, 6, 64, 48)
    assert len(cameras) == 6 and {c.width for c in cameras} == {64}
    core = scene.means[:2000]
    for camera in cameras:
        assert camera.center[2] > 1.0  # above the scene: a z-up hemisphere
        p = core @ camera.rotation.T + camera.translation
        u, v = camera.fx * p[:, 0] / p[:, 2] + camera.cx, camera.fy * p[:, 1] / p[:, 2] + camera.cy
        inside = (p[:, 2] > 0) & (u >= 0) & (u < 64) & (v >= 0) & (v < 48)
        assert inside.mean() > 0.95
        assert np.ptp(u[inside]) > 16  # and fill a fair part of the view


def _floor_scene(up: str, n=3000, seed=0):
    """A y-down (OpenCV, -y up) or other capture: a floor at height 0 and a box standing on it."""
    rng = np.random.default_rng(seed)
    floor = np.column_stack([rng.uniform(-2, 2, n), np.zeros(n), rng.uniform(-2, 2, n)])
    box = rng.uniform([-0.5, 0.0, -0.5], [0.5, 1.0, 0.5], (n // 3, 3))
    means = np.concatenate([floor, box])  # built y-up, then turned so that y goes to ``up``
    turn = {"y": np.eye(3), "-y": np.diag([1.0, -1.0, -1.0]), "z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])}
    means = means @ turn[up].T
    return GaussianScene.from_arrays(means, np.tile([1.0, 0, 0, 0], (len(means), 1)),
                                     np.full((len(means), 3), 0.03), np.full(len(means), 0.8),
                                     rng.uniform(0, 1, (len(means), 3)))


@pytest.mark.parametrize("up", ["y", "-y", "z"])
def test_the_up_axis_is_guessed_from_the_ground_plane(up):
    assert guess_up(_floor_scene(up))[0] == up
    assert guess_up(_blob_scene((0, 0, 0)))[0] is None  # no ground: no guess


def test_orbit_cameras_about_another_up_axis_look_down_on_the_floor(tmp_path):
    scene = _floor_scene("-y")
    up = axis_vector("-y")
    for camera in orbit_around(scene, 6, 64, 48, up):
        assert camera.center @ up > 0.5  # above the floor
        top, bottom = (camera.world_to_camera[:3, :3] @ p + camera.world_to_camera[:3, 3] for p in (up, 0 * up))
        assert top[1] / top[2] < bottom[1] / bottom[2]  # image up is the scene's up
    write_ply(scene, tmp_path / "point_cloud.ply")
    with pytest.warns(UserWarning, match="guessed the up axis -y from the ground plane"):
        guessed = plan_renders(discover(tmp_path), scene, 6, 48).cameras
    assert all(camera.center @ up > 0.5 for camera in guessed)
    with pytest.warns(UserWarning, match="no ground plane tells the up axis; rendering z-up views"):
        plan_renders(discover(tmp_path), _blob_scene((0, 0, 0)), 2, 48)


def test_render_views_without_cameras_writes_pngs_and_cameras(tmp_path):
    write_ply(_blob_scene((0, 0, 0), n=500), tmp_path / "point_cloud.ply")
    files = discover(tmp_path)
    from pairgs_ros.io.gaussians import read_gaussians

    folder, cameras = render_views(files, read_gaussians(files.gaussians), 3, 48, device="cpu", progress=False)
    assert folder == str(tmp_path / "renders") and len(cameras) == 3
    names = sorted(os.listdir(folder))[1:]
    assert names == [f"view_000{k}.png" for k in range(3)] and os.path.isfile(os.path.join(folder, "renders.json"))
    image = np.asarray(Image.open(os.path.join(folder, names[0])))
    assert image.shape == (48, 64, 3) and image.max() > 50
    written = read_cameras_json(tmp_path / "cameras.json")
    assert [c.name for c in written] == [c.name for c in cameras]


def test_render_views_uses_the_scenes_cameras(tmp_path):
    write_ply(random_scene(n=100), tmp_path / "point_cloud.ply")
    cameras = [Camera(world_to_camera=look_at((0, 0, -6.0 - k), (0, 0, 0)), fx=100, fy=100, cx=50, cy=40,
                      width=100, height=80, name=f"IMG_{k}.JPG") for k in range(5)]
    write_cameras_json(cameras, tmp_path / "cameras.json")
    before = (tmp_path / "cameras.json").read_text()
    files = discover(tmp_path)
    folder, used = render_views(files, random_scene(n=100), 3, 40, device="cpu", progress=False)
    assert [c.name for c in used] == ["IMG_0.JPG", "IMG_2.JPG", "IMG_4.JPG"]  # spread over the scene's cameras
    assert sorted(os.listdir(folder)) == ["IMG_0.png", "IMG_2.png", "IMG_4.png", "renders.json"]
    assert Image.open(os.path.join(folder, "IMG_0.png")).size == (50, 40)  # scaled to the height limit
    assert (tmp_path / "cameras.json").read_text() == before
    with pytest.warns(UserWarning, match="rendering all of them"):
        _, used = render_views(files, random_scene(n=100), 9, 40, device="cpu", progress=False)
    assert len(used) == 5
    with pytest.warns(UserWarning, match="--up y is not used: the views are rendered from the scene's cameras"):
        render_views(files, random_scene(n=100), 3, 40, device="cpu", progress=False, up="y")
    assert json.loads(before)[0]["img_name"] == "IMG_0.JPG"


def test_a_rerun_with_the_same_up_renders_from_the_cameras_it_made_without_a_warning(tmp_path):
    import warnings

    scene = _floor_scene("y", n=300)
    write_ply(scene, tmp_path / "point_cloud.ply")
    _, made = render_views(discover(tmp_path), scene, 2, 24, device="cpu", progress=False, up="y")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the cameras are those --up y made: nothing to say
        _, again = render_views(discover(tmp_path), scene, 2, 24, device="cpu", progress=False, up="y")
    assert [c.name for c in again] == [c.name for c in made]
    with pytest.warns(UserWarning, match="--up z is not used: the views are rendered from the scene's cameras"):
        render_views(discover(tmp_path), scene, 2, 24, device="cpu", progress=False, up="z")
