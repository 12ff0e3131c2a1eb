"""The method's parameters, validated the way scikit-learn validates estimator parameters.

Each parameter has a constraint (:class:`Interval`, :class:`Options` or :data:`BOOLEAN`); a value
of the wrong type (``k=10.5``, ``feature_level=0.0``, ``use_contribution="no"``) or out of range
is a :class:`~pairgs_ros.errors.PairGSError` naming the parameter, what it got and what it takes.
The same constraints declare the node's ROS parameters with their types.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Sequence

import numpy as np

from .errors import PairGSError
from .io.features import LEVEL_NAMES

STAGES = ("IN", "SP", "PA", "HC", "SR")
VARIANTS = ("full", "fast")
EDGE_MODES = ("directed", "undirected", "mutual")
INDEX_MODES = ("max", "center")
CLUSTERINGS = ("tree", "dbscan", "hdbscan")
#: what the view check of stage SR counts (docs/method.md, SR): contributions, or ID-map pixels (the paper's)
VIEW_CHECKS = ("contribution", "id-map")
#: where a build runs: auto is CUDA when available
DEVICES = ("auto", "cpu", "cuda")


def short_repr(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters: a message echoing a value stays one short line."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


@dataclass(frozen=True)
class Interval:
    """A number of ``kind`` ``int`` or ``float`` in [low, high] (an open end where ``closed`` says)."""

    kind: str
    low: Optional[float] = None
    high: Optional[float] = None
    closed: str = "both"  # "both", "left", "right" or "neither"

    def check(self, name: str, value: Any) -> Any:
        problem = self.problem(value)
        if problem is not None:
            raise PairGSError(f"parameter {name}={short_repr(self._normal(value))}: {problem}")
        return self._normal(value)

    def problem(self, value: Any) -> Optional[str]:
        """What is wrong with ``value`` ("expected an integer", …), or None when it fits."""
        integral = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        real = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if self.kind == "int" and not integral:
            return "expected an integer"
        if self.kind == "float" and not real:
            return "expected a number"
        value = self._normal(value)
        if not math.isfinite(value):
            return "expected a finite number"
        low_ok = self.low is None or (value >= self.low if self.closed in ("both", "left") else value > self.low)
        high_ok = self.high is None or (value <= self.high if self.closed in ("both", "right") else value < self.high)
        return None if low_ok and high_ok else f"expected {self.describe()}"

    def _normal(self, value: Any) -> Any:
        """``value`` as this kind's Python type where it has the type's shape, else unchanged."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return value
        if self.kind == "int":
            return int(value) if isinstance(value, numbers.Integral) else value
        return float(value)

    def describe(self) -> str:
        left = "[" if self.closed in ("both", "left") else "("
        right = "]" if self.closed in ("both", "right") else ")"
        if self.high is None:
            return f"{'an integer' if self.kind == 'int' else 'a number'} {'>=' if left == '[' else '>'} {self.low:g}"
        if self.low is None:
            return f"{'an integer' if self.kind == 'int' else 'a number'} {'<=' if right == ']' else '<'} {self.high:g}"
        return f"{'an integer' if self.kind == 'int' else 'a number'} in {left}{self.low:g}, {self.high:g}{right}"


@dataclass(frozen=True)
class Options:
    """One of a fixed set of strings."""

    values: Sequence[str]
    kind: str = "str"

    def check(self, name: str, value: Any) -> str:
        if not isinstance(value, str) or value not in self.values:
            raise PairGSError(f"parameter {name}={short_repr(value)}: choose one of {', '.join(self.values)}")
        return value


@dataclass(frozen=True)
class _Boolean:
    kind: str = "bool"

    def check(self, name: str, value: Any) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            raise PairGSError(f"parameter {name}={short_repr(value)}: expected true or false")
        return bool(value)


@dataclass(frozen=True)
class Text:
    """Any string (a path, a frame id)."""

    kind: str = "str"

    def check(self, name: str, value: Any) -> str:
        if not isinstance(value, str):
            raise PairGSError(f"parameter {name}={short_repr(value)}: expected a string")
        return value


@dataclass(frozen=True)
class FloatList:
    """A list of ``length`` finite numbers (a quaternion, a translation)."""

    length: int
    kind: str = "floats"

    def check(self, name: str, value: Any) -> list:
        ok = (not isinstance(value, (str, bytes)) and hasattr(value, "__len__") and len(value) == self.length
              and all(isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) for v in value))
        if not ok:
            raise PairGSError(f"parameter {name}={short_repr(value)}: expected {self.length} finite numbers")
        return [float(v) for v in value]


BOOLEAN = _Boolean()
TEXT = Text()


def check_values(values: Mapping[str, Any], constraints: Mapping[str, Any]) -> Dict[str, Any]:
    """``values`` checked (and normalised: ints as int, numbers as float) against ``constraints``."""
    return {name: constraints[name].check(name, value) for name, value in values.items()}


@dataclass(frozen=True)
class PairGSParams:
    """Every knob of the method, validated on construction; the defaults are the paper's but one
    (``view_check``).

    ``variant`` full lifts by contribution (PairGS), fast by projected centre (PairGS-Fast).
    The ablation switches (``edge_mode``, ``index_mode``, ``use_contribution``,
    ``scale_position``, ``clustering``) reproduce the paper's ablation table; ``view_check``
    ``"id-map"`` is the paper's view check of stage SR (the default deviates). ``part_levels`` > 0
    adds part evidence beyond the paper: the last ``part_levels`` TreeDBSCAN levels also require
    agreement in the masks of SAM level ``part_feature_level`` (1 = s). See ``docs/method.md`` for
    what each one does.
    """

    variant: str = "full"
    feature_level: int = 0
    pca_dim: int = 6
    k: int = 10
    lambda_sample: int = 20000
    theta_min: float = 0.6
    theta_max: float = 0.99
    levels: int = 10
    rho_min: float = 0.5
    tau_iou: float = 0.5
    view_check: str = "contribution"
    near: float = 0.01
    edge_mode: str = "directed"
    index_mode: str = "max"
    use_contribution: bool = True
    scale_position: bool = True
    clustering: str = "tree"
    part_levels: int = 0
    part_feature_level: int = 1
    seed: int = 0

    def __post_init__(self):
        for name, value in check_values(dataclasses.asdict(self), PARAM_CONSTRAINTS).items():
            object.__setattr__(self, name, value)
        if self.part_levels > self.levels:
            raise PairGSError(f"parameter part_levels={self.part_levels}: expected at most levels={self.levels}")
        if not self.theta_min < self.theta_max:
            raise PairGSError(f"parameters theta_min={self.theta_min}, theta_max={self.theta_max}: "
                              "need theta_min < theta_max")

    @property
    def thresholds(self) -> np.ndarray:
        """(levels,) the TreeDBSCAN thresholds θ_1 < … < θ_L."""
        return np.linspace(self.theta_min, self.theta_max, self.levels)

    def to_dict(self) -> Dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "PairGSParams":
        unknown = sorted(set(values) - set(PARAM_CONSTRAINTS))
        if unknown:
            raise PairGSError(f"unknown PairGS parameter(s): {', '.join(unknown)}")
        return cls(**values)


PARAM_CONSTRAINTS: Dict[str, Any] = {
    "variant": Options(VARIANTS),
    "feature_level": Interval("int", 0, len(LEVEL_NAMES) - 1),
    "pca_dim": Interval("int", 1),
    "k": Interval("int", 1),
    "lambda_sample": Interval("int", 1),
    "theta_min": Interval("float", 0, 1),
    "theta_max": Interval("float", 0, 1),
    "levels": Interval("int", 1),
    "rho_min": Interval("float", 0, 1),
    "tau_iou": Interval("float", 0, 1, closed="right"),
    "view_check": Options(VIEW_CHECKS),
    "near": Interval("float", 0, closed="neither"),
    "edge_mode": Options(EDGE_MODES),
    "index_mode": Options(INDEX_MODES),
    "use_contribution": BOOLEAN,
    "scale_position": BOOLEAN,
    "clustering": Options(CLUSTERINGS),
    "part_levels": Interval("int", 0),
    "part_feature_level": Interval("int", 0, len(LEVEL_NAMES) - 1),
    "seed": Interval("int", 0),
}
