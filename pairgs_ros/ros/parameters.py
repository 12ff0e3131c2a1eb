"""The node's ROS parameters: their specs, typed declaration, and the settings queries use.

Build parameters (the scene, the model's knobs, device, cache, encoder) are read when the node
configures and are read-only while it is configured; query and output parameters (``runtime``
below) can be set at any time and take effect from the next query. Both are checked with the
same constraints (``pairgs_ros.params``, ``pairgs_ros.target``) at start-up and when set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Optional

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..errors import PairGSError
from ..params import BOOLEAN, PARAM_CONSTRAINTS, TEXT, FloatList, Interval, Options, PairGSParams
from ..query import MODES
from ..target import TARGET_CONSTRAINTS, TARGET_DESCRIPTIONS, TargetOptions
from ..transform import Sim3


@dataclass(frozen=True)
class ParameterSpec:
    default: Any
    constraint: Any
    description: str
    runtime: bool = False  # settable while configured (query and output parameters)


def _target_specs() -> Dict[str, ParameterSpec]:
    defaults = TargetOptions()
    return {name: ParameterSpec(getattr(defaults, name), TARGET_CONSTRAINTS[name], TARGET_DESCRIPTIONS[name], True)
            for name in TARGET_CONSTRAINTS}


#: The node's own parameters; the PairGS hyper-parameters below are declared from PairGSParams.
NODE_PARAMETERS: Dict[str, ParameterSpec] = {
    "autostart": ParameterSpec(True, BOOLEAN, "configure and activate at start; false: a lifecycle manager "
                                              "drives the transitions"),
    "scene_dir": ParameterSpec("", TEXT, "scene folder: point_cloud/, cameras.json or sparse/0, language_features/"),
    "variant": ParameterSpec("full", PARAM_CONSTRAINTS["variant"],
                             "full: contribution-weighted lifting (PairGS); fast: centre-based (PairGS-Fast)"),
    "device": ParameterSpec("auto", Options(("auto", "cpu", "cuda")),
                            "where the tree is built: auto (CUDA when available), cpu or cuda"),
    "cache_dir": ParameterSpec("", TEXT, "model cache folder; empty: <scene_dir>/.pairgs_cache"),
    "text_encoder": ParameterSpec("auto", TEXT,
                                  "auto (the encoder the scene's meta.json names), minilm or openclip[:MODEL/TAG]"),
    "clip_checkpoint": ParameterSpec("", TEXT, "local OpenCLIP checkpoint file (nothing is downloaded)"),
    "frame_id": ParameterSpec("map", TEXT, "frame of the published clouds, pose and markers", True),
    "scene_scale": ParameterSpec(1.0, Interval("float", 0, closed="neither"),
                                 "sim(3) scene -> frame_id: scale s (p' = s R p + t)", True),
    "scene_rotation": ParameterSpec([0.0, 0.0, 0.0, 1.0], FloatList(4),
                                    "sim(3) scene -> frame_id: rotation R as quaternion x, y, z, w", True),
    "scene_translation": ParameterSpec([0.0, 0.0, 0.0], FloatList(3),
                                       "sim(3) scene -> frame_id: translation t (metres of frame_id)", True),
    "query_mode": ParameterSpec("auto", Options(MODES),
                                "default query mode: auto (plural for a plural noun phrase), best (one node) or "
                                "plural (the nodes above the largest score drop)", True),
    "plural_margin": ParameterSpec(0.05, Interval("float", 0, 2),
                                   "plural mode: nodes within this of the best are always selected", True),
    "min_score": ParameterSpec(-1.0, Interval("float", -1, 1),
                               "select nothing when the best score is below this (-1: always select)", True),
    "relevancy": ParameterSpec(False, BOOLEAN,
                               "score by LangSplat relevancy against canonical negatives instead of cosine", True),
    "reject_absent": ParameterSpec(True, BOOLEAN,
                                   "answer nothing (match false) when the best node fails the text encoder's "
                                   "absent-object rule", True),
    "publish_background": ParameterSpec(True, BOOLEAN, "publish ~/background (the other Gaussians)", True),
    "publish_colored": ParameterSpec(False, BOOLEAN, "publish ~/target_colored with packed rgb", True),
    "publish_normals": ParameterSpec(False, BOOLEAN, "publish ~/target_normals: x, y, z and normal_x/y/z", True),
    **_target_specs(),
}
PAIRGS_NODE_PARAMETERS = ("feature_level", "pca_dim", "k", "theta_min", "theta_max", "levels", "rho_min", "tau_iou",
                          "edge_mode", "index_mode", "use_contribution", "scale_position", "clustering")
_ROS_TYPES = {"int": ParameterType.PARAMETER_INTEGER, "float": ParameterType.PARAMETER_DOUBLE,
              "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
              "floats": ParameterType.PARAMETER_DOUBLE_ARRAY}


def parameter_specs() -> Dict[str, ParameterSpec]:
    """Every parameter the node declares, with its default, constraint and description."""
    defaults = PairGSParams()
    specs = dict(NODE_PARAMETERS)
    for name in PAIRGS_NODE_PARAMETERS:
        specs[name] = ParameterSpec(getattr(defaults, name), PARAM_CONSTRAINTS[name],
                                    f"PairGS parameter {name} (see docs/method.md)")
    return specs


def declare_typed(node: Node, specs: Dict[str, ParameterSpec]) -> Dict[str, Any]:
    """Declare ``specs`` on ``node`` with their ROS types; the values, checked.

    A whole number given for a floating-point parameter (``-p scene_scale:=2``) is taken as
    that number, as a user means it. rclpy has no public way to look at an override before
    declaring, hence ``_parameter_overrides``.
    """
    overrides = node._parameter_overrides
    values = {}
    for name, spec in specs.items():
        kind = spec.constraint.kind
        given = overrides.get(name)
        if given is not None and kind in ("float", "floats"):
            if given.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
            elif given.type_ == Parameter.Type.INTEGER_ARRAY:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in given.value])
        read_only = "" if spec.runtime else " (read-only while configured)"
        descriptor = ParameterDescriptor(description=spec.description + read_only, type=_ROS_TYPES[kind])
        default = [float(v) for v in spec.default] if kind == "floats" else spec.default
        try:
            value = node.declare_parameter(name, default, descriptor).value
        except InvalidParameterTypeException:
            got = overrides[name]
            raise PairGSError(f"parameter {name}={got.value!r}: expected {_type_word(kind)}, "
                              f"got {got.type_.name.lower().replace('_', ' ')}") from None
        values[name] = check_value(spec, name, value)
    return values


def check_value(spec: ParameterSpec, name: str, value: Any) -> Any:
    """``value`` checked against ``spec``'s constraint (ROS arrays as lists); PairGSError if bad."""
    return spec.constraint.check(name, list(value) if spec.constraint.kind == "floats" else value)


def _type_word(kind: str) -> str:
    return {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
            "floats": "a list of numbers"}[kind]


@dataclass(frozen=True)
class QuerySettings:
    """What the next query is answered with: the runtime parameters, checked together."""

    frame_id: str
    sim3: Sim3
    query_mode: str
    margin: float
    min_score: Optional[float]
    relevancy: bool
    reject_absent: bool
    publish_background: bool
    publish_colored: bool
    publish_normals: bool
    target: TargetOptions

    @classmethod
    def from_values(cls, values: Dict[str, Any]) -> "QuerySettings":
        """From checked parameter values; PairGSError when they do not fit together."""
        return cls(frame_id=values["frame_id"],
                   sim3=Sim3(values["scene_scale"], values["scene_rotation"], values["scene_translation"]),
                   query_mode=values["query_mode"], margin=values["plural_margin"],
                   min_score=None if values["min_score"] <= -1.0 else values["min_score"],
                   relevancy=values["relevancy"], reject_absent=values["reject_absent"],
                   publish_background=values["publish_background"],
                   publish_colored=values["publish_colored"], publish_normals=values["publish_normals"],
                   target=TargetOptions(**{name: values[name] for name in TARGET_CONSTRAINTS}))


def build_params(values: Dict[str, Any]) -> PairGSParams:
    """The PairGS parameters among the node's values."""
    return PairGSParams.from_dict({name: values[name] for name in PAIRGS_NODE_PARAMETERS + ("variant",)})
