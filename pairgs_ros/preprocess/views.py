"""The images a scene is preprocessed from: found on disk, or rendered from its Gaussians.

Found: ``--images DIR``, else ``images/`` in the scene folder (next to a COLMAP model), else the
source folder an INRIA 3DGS output names in its ``cfg_args``. An image's stem (its name without
the extension) must match a camera's, as the feature reader matches them.

Rendered (a splat file alone): N views drawn with the project's rasterizer in view-dependent SH
colour, from the scene's own cameras when it has them, else from cameras on a z-up hemisphere
fitted to the scene's bounds (which are written to ``cameras.json``).
"""

from __future__ import annotations

import ast
import math
import os
import warnings
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import numpy as np

from ..errors import PairGSError
from ..io.cameras.camera import Camera
from ..io.cameras.cameras_json import write_cameras_json
from ..io.cameras.reader import read_cameras
from ..io.cameras.rigs import orbit_cameras
from ..io.discovery import SceneFiles
from ..io.features import image_stem
from ..io.scene import GaussianScene

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
RENDER_FOLDER = "renders"
ORBIT_ELEVATIONS_DEG = (20.0, 45.0, 70.0)
ORBIT_FOV_X_DEG = 60.0
ORBIT_ASPECT = 4 / 3
#: bounds are fitted to the Gaussians at least this opaque, between these percentiles (floaters
#: far from the scene would otherwise push the cameras away)
ORBIT_MIN_OPACITY = 0.1
ORBIT_PERCENTILES = (2.0, 98.0)


@dataclass(frozen=True)
class ImageFile:
    """One input image: its path and the stem that names its view."""

    path: str
    stem: str


def list_images(folder: str) -> List[ImageFile]:
    """The images of ``folder`` sorted by name; PairGSError when there are none or it is unreadable."""
    if not os.path.isdir(folder):
        raise PairGSError("image folder does not exist", folder)
    try:
        names = sorted(os.listdir(folder))
    except OSError as exc:
        raise PairGSError(f"cannot read the image folder ({exc.strerror or exc})", folder) from None
    images, seen = [], {}
    for name in names:
        path = os.path.join(folder, name)
        if not name.lower().endswith(IMAGE_EXTENSIONS) or not os.path.isfile(path):
            continue
        stem = image_stem(name)
        if stem in seen:
            raise PairGSError(f"images {seen[stem]!r} and {name!r} have the same stem {stem!r}", folder)
        seen[stem] = name
        images.append(ImageFile(path, stem))
    if not images:
        raise PairGSError(f"no images ({', '.join(IMAGE_EXTENSIONS)}) in the folder", folder)
    return images


def read_cfg_args(path: str) -> Dict[str, object]:
    """The fields of an INRIA 3DGS ``cfg_args`` file, a ``Namespace(key=value, ...)`` repr, read
    as literals (never evaluated); fields that are not literals are left out."""
    try:
        with open(path, "r", encoding="utf-8") as handle:
            tree = ast.parse(handle.read().strip(), mode="eval")
    except (OSError, UnicodeDecodeError) as exc:
        raise PairGSError(f"cannot read cfg_args ({exc})", path) from None
    except SyntaxError:
        raise PairGSError("not a Namespace(...) text", path) from None
    call = tree.body
    if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id == "Namespace"):
        raise PairGSError("not a Namespace(...) text", path)
    fields = {}
    for keyword in call.keywords:
        try:
            fields[keyword.arg] = ast.literal_eval(keyword.value)
        except ValueError:
            continue
    return fields


def scene_image_folder(files: SceneFiles) -> str:
    """The scene's own photos: ``images/`` in the scene folder, else ``cfg_args``' source."""
    root = files.root or "."
    own = os.path.join(root, "images")
    if os.path.isdir(own):
        return own
    cfg = os.path.join(root, "cfg_args")
    hint = "pass --images DIR (or --render-views N to render views from the Gaussians)"
    if not os.path.isfile(cfg):
        raise PairGSError(f"scene has no images/ folder and no cfg_args naming its source; {hint}", root)
    fields = read_cfg_args(cfg)
    source, images = fields.get("source_path"), fields.get("images") or "images"
    if not isinstance(source, str) or not isinstance(images, str):
        raise PairGSError(f"cfg_args has no source_path; {hint}", cfg)
    bases = [source] if os.path.isabs(source) else [os.path.join(root, source), source]
    for base in bases:
        folder = os.path.join(base, images)
        if os.path.isdir(folder):
            return folder
    raise PairGSError(f"cfg_args names source {source!r} but {os.path.join(source, images)} is not a folder; "
                      f"{hint}", cfg)


def match_images(images: Sequence[ImageFile], cameras: Sequence[Camera], where: str) -> List[ImageFile]:
    """The images that have a camera (by stem); unmatched images and cameras are counted in one
    warning each."""
    stems = {image_stem(camera.name) for camera in cameras}
    kept = [image for image in images if image.stem in stems]
    if not kept:
        raise PairGSError(f"no image matches a camera by name (e.g. image {images[0].stem!r}, camera "
                          f"{image_stem(cameras[0].name)!r})", where)
    if len(kept) < len(images):
        missing = [image.stem for image in images if image.stem not in stems]
        warnings.warn(f"{where}: {len(missing)} image(s) have no camera and are skipped (e.g. {missing[0]!r})",
                      stacklevel=2)
    have = {image.stem for image in kept}
    lacking = [camera.name for camera in cameras if image_stem(camera.name) not in have]
    if lacking:
        warnings.warn(f"{where}: {len(lacking)} camera(s) have no image (e.g. {lacking[0]!r})", stacklevel=2)
    return kept


def fitted_size(width: int, height: int, max_side: int) -> Tuple[int, int]:
    """(width, height) after LangSplat's rule: taller than ``max_side`` → height ``max_side``."""
    if height <= max_side:
        return width, height
    return max(1, round(width * max_side / height)), max_side


def load_image(path: str, max_side: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB, scaled bilinearly to height ``max_side`` when taller."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            image = image.convert("RGB")
            size = fitted_size(image.width, image.height, max_side)
            if size != image.size:
                image = image.resize(size, Image.BILINEAR)
            return np.asarray(image, dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as exc:
        raise PairGSError(f"not a readable image ({' '.join(str(exc).split()) or type(exc).__name__})",
                          path) from None


def check_images(images: Sequence[ImageFile]) -> None:
    """Fail before any work on an image whose header cannot be read."""
    from PIL import Image, UnidentifiedImageError

    for image in images:
        try:
            with Image.open(image.path):  # identifies the format from the header
                pass
        except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as exc:
            raise PairGSError(f"not a readable image ({' '.join(str(exc).split()) or type(exc).__name__})",
                              image.path) from None


# --------------------------------------------------------------------------- rendered views


def orbit_around(scene: GaussianScene, count: int, width: int, height: int) -> List[Camera]:
    """``count`` cameras on a z-up hemisphere around the scene, far enough for the sphere around
    its (robust) bounding box to fill the narrower field of view."""
    opaque = scene.opacities >= ORBIT_MIN_OPACITY
    means = scene.means[opaque] if opaque.sum() >= 10 else scene.means
    low, high = np.percentile(means.astype(np.float64), ORBIT_PERCENTILES, axis=0)
    centre, radius = (low + high) / 2, max(float(np.linalg.norm(high - low)) / 2, 1e-6)
    half_x = math.radians(ORBIT_FOV_X_DEG) / 2
    half_y = math.atan(math.tan(half_x) * height / width)
    distance = 1.1 * radius / math.sin(min(half_x, half_y))
    return orbit_cameras(centre, distance, ORBIT_ELEVATIONS_DEG, count, width, height, fov_x_deg=ORBIT_FOV_X_DEG)


def view_cameras(files: SceneFiles, scene: GaussianScene, count: int, max_side: int) -> Tuple[List[Camera], bool]:
    """The cameras to render and whether they are new (orbit cameras) rather than the scene's."""
    if files.cameras is not None:
        cameras = read_cameras(files.cameras, files.cameras_format)
        if count > len(cameras):
            warnings.warn(f"{files.cameras}: --render-views {count} but the scene has {len(cameras)} cameras; "
                          "rendering all of them", stacklevel=2)
        picked = np.unique(np.linspace(0, len(cameras) - 1, min(count, len(cameras))).round().astype(int))
        return [cameras[i].scaled(*fitted_size(cameras[i].width, cameras[i].height, max_side)) for i in picked], False
    return orbit_around(scene, count, max(1, round(max_side * ORBIT_ASPECT)), max_side), True


def render_views(files: SceneFiles, scene: GaussianScene, count: int, max_side: int, device="auto",
                 progress: bool = True) -> Tuple[str, List[Camera]]:
    """Render ``count`` views into ``SCENE/renders/<stem>.png`` (and ``cameras.json`` for new
    cameras), atomically; returns the folder and the cameras."""
    from tqdm import tqdm

    from ..raster import prepare, render, save_png
    from ..raster.sh import sh_colors

    root = files.root or "."
    if not os.access(root, os.W_OK | os.X_OK):  # before any render, not after the first
        raise PairGSError(f"scene folder is not writable: --render-views writes {RENDER_FOLDER}/ and cameras.json "
                          "there (copy the scene somewhere writable)", root)
    cameras, new = view_cameras(files, scene, count, max_side)
    folder = os.path.join(root, RENDER_FOLDER)
    prepared = prepare(scene, device)
    for camera in tqdm(cameras, desc="render", unit="view", disable=not progress):
        rgb, _ = render(prepared, camera, colors=sh_colors(scene, camera))
        save_png(os.path.join(folder, f"{image_stem(camera.name)}.png"), np.clip(rgb, 0.0, 1.0))
    if new:
        write_cameras_json(cameras, os.path.join(root, "cameras.json"))
    return folder, cameras
