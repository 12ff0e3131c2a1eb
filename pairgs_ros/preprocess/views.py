"""The images a scene is preprocessed from: found on disk, or rendered from its Gaussians.

Found: ``--images DIR``, else ``images/`` in the scene folder (next to a COLMAP model), else the
source folder an INRIA 3DGS output names in its ``cfg_args``. An image's stem (its name without
the extension) must match a camera's, as the feature reader matches them.

Rendered (a splat file alone): N views drawn with the project's rasterizer in view-dependent SH
colour, from the scene's own cameras when it has them, else from cameras on a hemisphere about
the up axis (``--up``, or guessed from the Gaussians' ground plane) fitted to the scene's bounds
(which are written to ``cameras.json``). ``renders/renders.json`` records the splat file's
content hash and the cameras: a rerun with both unchanged reuses the renders.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import json
import math
import os
import warnings
from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..cache import file_hashes
from ..errors import PairGSError
from ..io.atomic import atomic_write_text
from ..io.cameras.camera import Camera
from ..io.cameras.cameras_json import write_cameras_json
from ..io.cameras.reader import read_cameras
from ..io.cameras.rigs import orbit_cameras
from ..io.discovery import SceneFiles
from ..io.features import image_stem
from ..io.jsonfile import read_json
from ..io.scene import GaussianScene

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
RENDER_FOLDER = "renders"
RENDER_RECORD = "renders.json"
#: --up: a signed axis, or auto (guessed from the Gaussians)
UP_CHOICES = ("auto", "x", "y", "z", "-x", "-y", "-z")
#: auto: the ground is the slab of this share of the range at the low end of the up axis, and
#: holds at least this share of the opaque Gaussians, twice as many as any other axis' slab
GROUND_SLAB = 0.05
GROUND_SHARE = 0.2
#: ... of the range between these percentiles of the heights (the upper one low: floaters far
#: above a scene would otherwise widen the slab)
GROUND_PERCENTILES = (2.0, 90.0)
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


def check_images(images: Sequence[ImageFile], cameras: Sequence[Camera] = ()) -> None:
    """Fail before any work on an image whose header cannot be read, or whose aspect ratio is not
    its camera's (``cameras`` matched by stem; another image's camera then maps every mask wrong)."""
    from PIL import Image, UnidentifiedImageError

    by_stem = {image_stem(camera.name): camera for camera in cameras}
    for image in images:
        try:
            with Image.open(image.path) as opened:  # identifies the format from the header
                width, height = opened.size
        except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as exc:
            raise PairGSError(f"not a readable image ({' '.join(str(exc).split()) or type(exc).__name__})",
                              image.path) from None
        camera = by_stem.get(image.stem)
        # a downscaled copy (images_2/) rounds its sides: allow a pixel of that
        if camera is not None and abs(height - width * camera.height / camera.width) > 1 + height / 200:
            raise PairGSError(f"image is {width}x{height}, another aspect ratio than its camera {camera.name!r} "
                              f"({camera.width}x{camera.height}): images of another capture or crop?", image.path)


# --------------------------------------------------------------------------- rendered views


def _opaque_means(scene: GaussianScene) -> np.ndarray:
    opaque = scene.opacities >= ORBIT_MIN_OPACITY
    return (scene.means[opaque] if opaque.sum() >= 10 else scene.means).astype(np.float64)


def axis_vector(name: str) -> np.ndarray:
    """The unit vector of a signed axis name (``y``, ``-z``)."""
    vector = np.zeros(3)
    vector["xyz".index(name[-1])] = -1.0 if name.startswith("-") else 1.0
    return vector


def guess_up(scene: GaussianScene) -> Tuple[Optional[str], float]:
    """The signed axis whose low end holds a ground plane, and the share of the opaque Gaussians
    in that slab; (None, the best share) when no axis holds one clearly (an object, a scattered
    scene).

    The ground (a floor, a table) is the densest slab of a capture at one end of its up axis; a
    capture's axes are its cameras', so up is one of them, signed."""
    means = _opaque_means(scene)
    shares = {}
    for name in UP_CHOICES[1:]:
        height = means @ axis_vector(name)
        low, high = np.percentile(height, GROUND_PERCENTILES)
        shares[name] = float(np.mean((height >= low) & (height < low + GROUND_SLAB * (high - low))))
    best = max(shares, key=shares.get)
    others = max(share for name, share in shares.items() if name[-1] != best[-1])
    return (best if shares[best] >= GROUND_SHARE and shares[best] >= 2 * others else None), shares[best]


def orbit_around(scene: GaussianScene, count: int, width: int, height: int, up=(0.0, 0.0, 1.0)) -> List[Camera]:
    """``count`` cameras on a hemisphere about ``up`` around the scene, far enough for the sphere
    around its (robust) bounding box to fill the narrower field of view."""
    means = _opaque_means(scene)
    low, high = np.percentile(means, ORBIT_PERCENTILES, axis=0)
    centre, radius = (low + high) / 2, max(float(np.linalg.norm(high - low)) / 2, 1e-6)
    half_x = math.radians(ORBIT_FOV_X_DEG) / 2
    half_y = math.atan(math.tan(half_x) * height / width)
    distance = 1.1 * radius / math.sin(min(half_x, half_y))
    return orbit_cameras(centre, distance, ORBIT_ELEVATIONS_DEG, count, width, height, fov_x_deg=ORBIT_FOV_X_DEG,
                         up=up)


def _up_vector(up: str, scene: GaussianScene, where: str) -> np.ndarray:
    """--up as a unit vector; ``auto`` guessed from the ground plane, with a warning either way."""
    if up != "auto":
        return axis_vector(up)
    name, share = guess_up(scene)
    if name is None:
        warnings.warn(f"{where}: no ground plane tells the up axis; rendering z-up views: pass --up "
                      "x|y|z|-x|-y|-z if they come out sideways", stacklevel=3)
        return axis_vector("z")
    warnings.warn(f"{where}: guessed the up axis {name} from the ground plane ({share:.0%} of the Gaussians lie at "
                  "its low end); pass --up to choose another", stacklevel=3)
    return axis_vector(name)


def view_cameras(files: SceneFiles, scene: GaussianScene, count: int, max_side: int, up: str = "auto",
                 made_with: Optional[str] = None) -> Tuple[List[Camera], bool]:
    """The cameras to render and whether they are new (orbit cameras about ``up``) rather than
    the scene's; ``made_with`` is the ``--up`` of the run that made the scene's cameras, if one did."""
    if files.cameras is not None:
        if up not in ("auto", made_with):
            warnings.warn(f"{files.cameras}: --up {up} is not used: the views are rendered from the scene's "
                          "cameras (remove that file and renders/ to render new views)", stacklevel=2)
        cameras = read_cameras(files.cameras, files.cameras_format)
        if count > len(cameras):
            warnings.warn(f"{files.cameras}: --render-views {count} but the scene has {len(cameras)} cameras; "
                          "rendering all of them", stacklevel=2)
        picked = np.unique(np.linspace(0, len(cameras) - 1, min(count, len(cameras))).round().astype(int))
        return [cameras[i].scaled(*fitted_size(cameras[i].width, cameras[i].height, max_side)) for i in picked], False
    vector = _up_vector(up, scene, files.gaussians)
    return orbit_around(scene, count, max(1, round(max_side * ORBIT_ASPECT)), max_side, vector), True


def _cameras_key(cameras: Sequence[Camera]) -> str:
    """A hash of what a render depends on in ``cameras``, at 7 digits: orbit cameras read back from
    the cameras.json they were written to hash the same."""
    digest = hashlib.sha256()
    for camera in cameras:
        numbers = [*camera.world_to_camera[:3].ravel(), camera.fx, camera.fy, camera.cx, camera.cy]
        digest.update(f"{camera.name}\0{camera.width}x{camera.height}\0".encode())
        digest.update(" ".join(f"{value:.6e}" for value in numbers).encode())
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class RenderPlan:
    """The views to render from the Gaussians, planned before anything is written.

    Attributes
    ----------
    root : str
        The scene folder.
    cameras : list of Camera
    new : bool
        Orbit cameras, written to ``cameras.json`` once rendered.
    key : str
        Hash of the splat file's content and the cameras; renders recorded with it are reused.
    splat : dict
        The splat file's content hash entry (:func:`pairgs_ros.cache.file_hashes`), kept in the
        record so that a rerun does not read the file again.
    up : str or None
        The ``--up`` the cameras were made with (None: the scene's own).
    """

    root: str
    cameras: List[Camera]
    new: bool
    key: str
    splat: Mapping[str, dict]
    up: Optional[str] = None

    @property
    def folder(self) -> str:
        return os.path.join(self.root, RENDER_FOLDER)

    def images(self) -> List[ImageFile]:
        return [ImageFile(os.path.join(self.folder, f"{image_stem(camera.name)}.png"), image_stem(camera.name))
                for camera in self.cameras]

    def rendered(self) -> bool:
        """Whether ``renders/`` holds these views already (recorded with this key, every PNG there)."""
        return _render_record(self.folder).get("key") == self.key and \
            all(os.path.isfile(image.path) for image in self.images())

    def render(self, scene: GaussianScene, device="auto", progress: bool = True) -> int:
        """Render the views (unless :meth:`rendered`), each PNG atomically, then the record and,
        for new cameras, ``cameras.json``; the number of views rendered."""
        if self.rendered():
            return 0
        from tqdm import tqdm

        from ..raster import prepare, render, save_png
        from ..raster.sh import sh_colors

        with contextlib.suppress(FileNotFoundError):  # until all are new, the PNGs are of no one key
            os.unlink(os.path.join(self.folder, RENDER_RECORD))
        prepared = prepare(scene, device)
        for camera, image in zip(tqdm(self.cameras, desc="render", unit="view", disable=not progress), self.images()):
            rgb, _ = render(prepared, camera, colors=sh_colors(scene, camera))
            save_png(image.path, np.clip(rgb, 0.0, 1.0))
        if self.new:
            write_cameras_json(self.cameras, os.path.join(self.root, "cameras.json"))
        atomic_write_text(os.path.join(self.folder, RENDER_RECORD),
                          json.dumps({"key": self.key, "splat": dict(self.splat), "up": self.up}, indent=1) + "\n")
        return len(self.cameras)


def _render_record(folder: str) -> Dict:
    """``renders/renders.json``, or {} when it is missing or not a record (it is only a cache)."""
    try:
        record = read_json(os.path.join(folder, RENDER_RECORD))
    except PairGSError:
        return {}
    return record if isinstance(record, dict) else {}


def plan_renders(files: SceneFiles, scene: GaussianScene, count: int, max_side: int, up: str = "auto") -> RenderPlan:
    """The views ``--render-views count`` renders into ``SCENE/renders/``; PairGSError when the
    scene folder cannot take them (checked before any render)."""
    root = files.root or "."
    if not os.access(root, os.W_OK | os.X_OK):
        raise PairGSError(f"scene folder is not writable: --render-views writes {RENDER_FOLDER}/ and cameras.json "
                          "there (copy the scene somewhere writable)", root)
    record = _render_record(os.path.join(root, RENDER_FOLDER))
    cameras, new = view_cameras(files, scene, count, max_side, up, record.get("up"))
    splat = file_hashes([files.gaussians], record.get("splat"))
    key = hashlib.sha256(f"{next(iter(splat.values()))['sha256']}\0{_cameras_key(cameras)}".encode()).hexdigest()
    return RenderPlan(root, cameras, new, key[:16], splat, up if new else record.get("up"))


def render_views(files: SceneFiles, scene: GaussianScene, count: int, max_side: int, device="auto",
                 progress: bool = True, up: str = "auto") -> Tuple[str, List[Camera]]:
    """Render ``count`` views into ``SCENE/renders/<stem>.png`` (and ``cameras.json`` for new
    cameras), reusing renders of the same splat file and cameras; returns the folder and the cameras."""
    plan = plan_renders(files, scene, count, max_side, up)
    plan.render(scene, device, progress)
    return plan.folder, plan.cameras
