"""The knobs of ``pairgs synth`` (:class:`SynthOptions`): scene size, views, and every rate of
the SAM and CLIP emulation, read from a JSON file (or one shipped in ``presets/``, by name) or
given as arguments."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass
from typing import Tuple

from ..errors import PairGSError, PathLike
from .layout import OBJECT_NAMES

_PRESETS = os.path.join(os.path.dirname(__file__), "presets")


def shipped_options() -> Tuple[str, ...]:
    """Names of the options files shipped with the package (``v1``: the first emulation's
    values, so that its scenes and figures can be made again bit for bit)."""
    return tuple(sorted(name[:-len(".json")] for name in os.listdir(_PRESETS) if name.endswith(".json")))


@dataclass(frozen=True)
class SynthOptions:
    """Generator knobs (defaults: the benchmark's). A change of a default of the emulation
    (the rates and noise below) needs a written reason in docs/eval/emulation.md."""

    n_gaussians: int = 200_000
    train_views: int = 100
    eval_views: int = 8
    width: int = 320
    height: int = 240
    noise_fraction: float = 0.03
    part_split_rate: float = 0.3     # views where an object's parts get masks of their own
    merge_rate: float = 0.2          # views where touching objects share one mask
    jitter_px: int = 2               # boundary jitter, up to this many pixels
    small_px: int = 60               # masks smaller than this ...
    miss_rate: float = 0.5           # ... are missed at this rate
    no_mask_rate: float = 0.02       # share of pixels left without a mask (in blobs)
    feature_noise: float = 0.08      # view-dependent noise on mask features
    objects: Tuple[str, ...] = ()    # objects to place (their parts come along); empty: all
    # --- the Gaussians (emulation v2, docs/eval/emulation.md; these defaults keep v1's)
    gaussian_model: int = 1          # 1: evenly spaced opaque points (v1); 2: as a trained 3DGS leaves them
    detail_contrast: float = 1.0     # density on edges, texture and curvature over flat surfaces (2)
    overlap: float = 1.0             # median largest scale per 8th-neighbour distance (2)
    size_jitter: float = 0.0         # std of the log size of a Gaussian about its spacing's (2)
    anisotropy: float = 0.0          # median log ratio of in-plane size to thickness (2)
    transparent_fraction: float = 0.0  # near-transparent fuzz and Gaussians under the surface (2)
    floater_fraction: float = 0.0    # floaters in free space in front of the cameras (2)
    room_fraction: float = 0.0       # floor and walls around the table (2)
    silhouette_fit: float = 0.0      # overhang (training pixels) past which Gaussians shrink to the surface (2); 0: off
    # SAM's and CLIP's further traits (docs/eval/emulation.md); these defaults leave them out, as v1
    thin_miss_rate: float = 0.0      # masks that lose their thin structures ...
    thin_px: int = 2                 # ... those an opening of this many pixels removes
    fragment_rate: float = 0.0       # masks of a textured entity cut into 2-4 fragments
    leak_rate: float = 0.0           # masks that leak over one side ...
    leak_px: int = 8                 # ... by up to this many pixels
    clip_content: float = 1.0        # weight of the captions in a mask feature ...
    clip_shared: float = 0.0         # ... of the direction all captions share ...
    clip_gap: float = 0.0            # ... and of the image-side offset (CLIP's modality gap)
    part_confusion: float = 0.0      # share of a part mask's caption taken from its object's
    colour_confusion: float = 0.0    # share of a caption's embedding taken from its colourless one
    salience_power: float = 1.0      # pixel shares raised to this power mix a merged mask's feature

    @classmethod
    def from_json(cls, path: PathLike, **overrides) -> "SynthOptions":
        """Options from a JSON object of field values (``pairgs synth --options``): a file, or
        the name of a shipped one (:func:`shipped_options`); unknown fields and values of the
        wrong type are errors naming them. ``overrides`` win over the file."""
        if os.fspath(path) in shipped_options():
            path = os.path.join(_PRESETS, f"{os.fspath(path)}.json")
        try:
            with open(path, encoding="utf-8") as handle:
                values = json.load(handle)
        except FileNotFoundError:
            raise PairGSError(f"no such file (shipped options: {', '.join(shipped_options())})", path) from None
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise PairGSError(f"not valid JSON ({type(exc).__name__})", path) from None
        if not isinstance(values, dict):
            raise PairGSError("expected a JSON object of SynthOptions fields", path)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - set(fields))
        if unknown:
            raise PairGSError(f"unknown option(s) {', '.join(unknown)}; known: {', '.join(fields)}", path)
        for name, value in values.items():
            default = getattr(cls, name) if name != "objects" else ()
            if name == "objects":
                if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
                    raise PairGSError("option objects must be a list of names", path)
                values[name] = tuple(value)
            elif isinstance(default, bool) or not isinstance(value, (int, float)) or isinstance(value, bool) \
                    or (isinstance(default, int) and not isinstance(value, int)):
                raise PairGSError(f"option {name}={value!r}: expected {type(default).__name__}", path)
        return cls(**{**values, **overrides})

    def __post_init__(self):
        unknown = sorted(set(self.objects) - set(OBJECT_NAMES))
        if unknown:
            raise PairGSError(f"unknown object name(s) {', '.join(unknown)}; known: {', '.join(OBJECT_NAMES)}")
        if not 10_000 <= self.n_gaussians <= 5_000_000:
            raise PairGSError(f"size {self.n_gaussians} Gaussians is out of range 10000..5000000")
        if not (1 <= self.train_views <= 1000 and 0 <= self.eval_views <= 100):
            raise PairGSError("views out of range: train 1..1000, eval 0..100")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise PairGSError("image size out of range 16..4096")
        for name in ("noise_fraction", "part_split_rate", "merge_rate", "miss_rate", "no_mask_rate",
                     "thin_miss_rate", "fragment_rate", "leak_rate", "part_confusion", "colour_confusion",
                     *_V2_FRACTIONS):
            if not 0 <= getattr(self, name) <= 1:
                raise PairGSError(f"{name} must lie in [0, 1]")
        if self.gaussian_model not in (1, 2):
            raise PairGSError(f"gaussian_model {self.gaussian_model}: expected 1 or 2")
        if self.gaussian_model == 1:
            changed = [f.name for f in dataclasses.fields(self) if f.name in _V2_FIELDS
                       and getattr(self, f.name) != f.default]
            if changed:
                raise PairGSError(f"option(s) {', '.join(changed)} need gaussian_model 2")
        elif not (self.detail_contrast >= 1 and self.overlap > 0 and self.size_jitter >= 0 and self.anisotropy >= 0
                  and self.silhouette_fit >= 0):
            raise PairGSError("gaussian_model 2 needs detail_contrast >= 1, overlap > 0, "
                              "size_jitter >= 0, anisotropy >= 0 and silhouette_fit >= 0")
        elif sum(getattr(self, name) for name in _V2_FRACTIONS) + self.noise_fraction > 0.8:
            raise PairGSError("noise, transparent, floater and room fractions together exceed 0.8")
        if self.thin_px < 1 or self.leak_px < 1:
            raise PairGSError("thin_px and leak_px must be at least 1")
        if self.clip_content <= 0 or min(self.clip_shared, self.clip_gap, self.salience_power) < 0:
            raise PairGSError("clip_content must be > 0; clip_shared, clip_gap and salience_power >= 0")


#: fields only emulation v2's Gaussians read, and those of them that are shares of all Gaussians
_V2_FIELDS = ("detail_contrast", "overlap", "size_jitter", "anisotropy", "transparent_fraction", "floater_fraction",
              "room_fraction", "silhouette_fit")
_V2_FRACTIONS = ("transparent_fraction", "floater_fraction", "room_fraction")
