"""The node's ROS parameters: their specs, their rclpy descriptors, and the settings queries use.

Build parameters (the scene, the model's knobs, device, cache, encoder) are read-only: they are
given at start (``-p`` or the params file) and read when the node configures. Query and output
parameters (``runtime`` below) can be set at any time and take effect from the next query.
Each is declared with a ``ParameterDescriptor`` (description, range, options, read-only) made
from its constraint (``pairgs_ros.params``, ``pairgs_ros.target``), as nav2 declares its
parameters, so that ``ros2 param describe`` shows them; the constraint checks every value at
start-up and when set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..answer import AnswerSettings
from ..errors import PairGSError
from ..io.discovery import SceneFiles
from ..params import BOOLEAN, PARAM_CONSTRAINTS, TEXT, FloatList, Interval, Options, PairGSParams
from ..query import MODES
from ..target import TARGET_CONSTRAINTS, TARGET_DESCRIPTIONS, TargetOptions
from ..transform import Sim3
from . import outputs, shim


@dataclass(frozen=True)
class ParameterSpec:
    default: Any
    constraint: Any
    description: str
    runtime: bool = False  # settable at any time (query and output parameters); else read-only


#: The node's own parameters, besides the outputs' switches and the PairGS hyper-parameters.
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
    "frame_id": ParameterSpec("pairgs_scene", TEXT, "frame of the published clouds, pose and markers: the scene "
                                                    "scaled to metres; a static tf2 transform places it on the robot "
                                                    "(pairgs register)", True),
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
    "centred": ParameterSpec(True, BOOLEAN,
                             "score node features less the scene's mean node feature (false: as built, the "
                             "paper's scoring, with the absent-object rule relevancy >= 0.40)", True),
    "reject_absent": ParameterSpec(True, BOOLEAN,
                                   "answer nothing (match false) when the best node fails the text encoder's "
                                   "absent-object rule", True),
}
PAIRGS_NODE_PARAMETERS = ("feature_level", "pca_dim", "k", "theta_min", "theta_max", "levels", "rho_min", "tau_iou",
                          "view_check", "edge_mode", "index_mode", "use_contribution", "scale_position", "clustering")
_ROS_TYPES = {"int": ParameterType.PARAMETER_INTEGER, "float": ParameterType.PARAMETER_DOUBLE,
              "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
              "floats": ParameterType.PARAMETER_DOUBLE_ARRAY}
_INT64 = 2 ** 63 - 1


def parameter_specs() -> Dict[str, ParameterSpec]:
    """Every parameter the node declares, with its default, constraint and description."""
    pairgs, target = PairGSParams(), TargetOptions()
    return {**NODE_PARAMETERS,
            **{name: ParameterSpec(output.default, BOOLEAN, f"publish ~/{output.topic}: {output.what}", True)
               for name, output in outputs.switches().items()},
            **{name: ParameterSpec(getattr(target, name), TARGET_CONSTRAINTS[name], TARGET_DESCRIPTIONS[name], True)
               for name in TARGET_CONSTRAINTS},
            **{name: ParameterSpec(getattr(pairgs, name), PARAM_CONSTRAINTS[name],
                                   f"PairGS parameter {name} (see docs/method.md)") for name in PAIRGS_NODE_PARAMETERS}}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The rclpy descriptor of ``spec``: its description, type, read-only flag, and its range
    (Interval; an open end is the largest number, an open bound's strictness is said in words
    and checked by the constraint) or its options in ``additional_constraints``."""
    constraint = spec.constraint
    result = ParameterDescriptor(description=spec.description, type=_ROS_TYPES[constraint.kind],
                                 read_only=not spec.runtime)
    if isinstance(constraint, Interval):
        result.additional_constraints = constraint.describe()
        if constraint.kind == "int":
            result.integer_range = [IntegerRange(
                from_value=-_INT64 if constraint.low is None else int(constraint.low),
                to_value=_INT64 if constraint.high is None else int(constraint.high), step=0)]
        else:
            result.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if constraint.low is None else float(constraint.low),
                to_value=math.inf if constraint.high is None else float(constraint.high), step=0.0)]
    elif isinstance(constraint, Options):
        result.additional_constraints = f"one of: {', '.join(constraint.values)}"
    elif isinstance(constraint, FloatList):
        result.additional_constraints = f"{constraint.length} finite numbers"
    return result


def declare(node: Node, specs: Mapping[str, ParameterSpec]) -> None:
    """Declare ``specs`` on ``node``; PairGSError (one line naming the parameter) for a value
    given at start that does not fit.

    A whole number given for a floating-point parameter (``-p scene_scale:=2``) is taken as
    that number, as a user means it.
    """
    overrides = shim.parameter_overrides(node)
    for name, spec in specs.items():
        kind = spec.constraint.kind
        given = overrides.get(name)
        if given is not None and kind in ("float", "floats"):
            if given.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
            elif given.type_ == Parameter.Type.INTEGER_ARRAY:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in given.value])
        default = [float(v) for v in spec.default] if kind == "floats" else spec.default
        try:
            value = node.declare_parameter(name, default, descriptor(spec)).value
        except InvalidParameterTypeException:
            got = overrides[name]
            raise PairGSError(f"parameter {name}={got.value!r}: expected {_type_word(kind)}, "
                              f"got {got.type_.name.lower().replace('_', ' ')}") from None
        except InvalidParameterValueException as exc:  # out of the descriptor's range: say it our way
            check_value(spec, name, overrides[name].value)
            raise PairGSError(f"parameter {name}: {exc}") from None
        check_value(spec, name, value)


def check_value(spec: ParameterSpec, name: str, value: Any) -> Any:
    """``value`` checked against ``spec``'s constraint (ROS arrays as lists); PairGSError if bad."""
    return spec.constraint.check(name, list(value) if spec.constraint.kind == "floats" else value)


def _type_word(kind: str) -> str:
    return {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
            "floats": "a list of numbers"}[kind]


@dataclass(frozen=True)
class QuerySettings:
    """What the next query is answered with: the runtime parameters, checked together.

    ``publish`` says for each output switch (``publish_background``, …) whether it is on;
    ``answer`` is what the library's answer path takes.
    """

    frame_id: str
    publish: Mapping[str, bool]
    answer: AnswerSettings

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> "QuerySettings":
        """From checked parameter values; PairGSError when they do not fit together."""
        return cls(frame_id=values["frame_id"], publish={name: values[name] for name in outputs.switches()},
                   answer=AnswerSettings(
                       sim3=Sim3(values["scene_scale"], values["scene_rotation"], values["scene_translation"]),
                       query_mode=values["query_mode"], margin=values["plural_margin"],
                       min_score=None if values["min_score"] <= -1.0 else values["min_score"],
                       relevancy=values["relevancy"], reject_absent=values["reject_absent"],
                       centred=values["centred"],
                       target=TargetOptions(**{name: values[name] for name in TARGET_CONSTRAINTS})))


class NodeParameters:
    """The parameters of ``node``, declared: rclpy holds the values, ``settings`` is derived from
    them after every change (rclpy calls ``check`` first; a rejected change leaves both) and
    handed to ``on_change``."""

    def __init__(self, node: Node, on_change: Callable[[QuerySettings], None]):
        self._node, self._on_change = node, on_change
        self.specs = parameter_specs()
        declare(node, self.specs)
        self.settings = QuerySettings.from_values(self.values())
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._changed)

    def _changed(self, parameters: List[Parameter]) -> None:
        self.settings = QuerySettings.from_values(self.values())
        self._on_change(self.settings)

    def values(self) -> Dict[str, Any]:
        """Every parameter's current value, checked (ROS arrays as lists)."""
        return {name: check_value(spec, name, self._node.get_parameter(name).value)
                for name, spec in self.specs.items()}

    def build_params(self, files: SceneFiles) -> PairGSParams:
        """The PairGS parameters: those the scene was last built with (as ``pairgs query`` takes
        them), with the node's values other than the defaults over them. Other than the defaults,
        not given at start: the params file lists every parameter at its default."""
        from ..pipeline import remembered_params  # the build's imports only when configuring

        values = self.values()
        given = {name: values[name] for name in PAIRGS_NODE_PARAMETERS + ("variant",)
                 if values[name] != self.specs[name].default}
        return remembered_params(files, values["cache_dir"] or None, given)

    def _check(self, parameters: List[Parameter]) -> SetParametersResult:
        """Each new value against its constraint, then the runtime values together (a zero
        quaternion fits FloatList(4) but is no rotation). rclpy has checked types, ranges and
        read-only already, and refused undeclared names; rclpy's own (``use_sim_time``) pass."""
        values = self.values()
        try:
            for parameter in (p for p in parameters if p.name in self.specs):
                values[parameter.name] = check_value(self.specs[parameter.name], parameter.name, parameter.value)
            QuerySettings.from_values(values)
        except PairGSError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
