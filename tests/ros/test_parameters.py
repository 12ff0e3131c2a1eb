"""The node's parameter specs and their rclpy descriptors; the params file and the docs list
them all. No ROS running (test_node describes the parameters of a running node)."""

import math

import pytest
import yaml
from conftest import ROOT
from rcl_interfaces.msg import ParameterType

from pairgs_ros.errors import PairGSError
from pairgs_ros.params import PairGSParams
from pairgs_ros.ros.parameters import PAIRGS_NODE_PARAMETERS, QuerySettings, descriptor, parameter_specs

SPECS = parameter_specs()
_INT64 = 2 ** 63 - 1


@pytest.mark.parametrize("name, kind, ranges, constraint", [
    ("feature_level", ParameterType.PARAMETER_INTEGER, ("int", 0, 3), "an integer in [0, 3]"),
    ("k", ParameterType.PARAMETER_INTEGER, ("int", 1, _INT64), "an integer >= 1"),
    ("target_max_points", ParameterType.PARAMETER_INTEGER, ("int", 0, _INT64), "an integer >= 0"),
    ("min_score", ParameterType.PARAMETER_DOUBLE, ("float", -1.0, 1.0), "a number in [-1, 1]"),
    ("tau_iou", ParameterType.PARAMETER_DOUBLE, ("float", 0.0, 1.0), "a number in (0, 1]"),
    ("scene_scale", ParameterType.PARAMETER_DOUBLE, ("float", 0.0, math.inf), "a number > 0"),
    ("query_mode", ParameterType.PARAMETER_STRING, None, "one of: auto, best, plural"),
    ("device", ParameterType.PARAMETER_STRING, None, "one of: auto, cpu, cuda"),
    ("scene_rotation", ParameterType.PARAMETER_DOUBLE_ARRAY, None, "4 finite numbers"),
    ("publish_normals", ParameterType.PARAMETER_BOOL, None, ""),
])
def test_descriptors_carry_the_constraints(name, kind, ranges, constraint):
    described = descriptor(SPECS[name])
    assert described.type == kind and described.additional_constraints == constraint
    assert described.description == SPECS[name].description
    if ranges is None:
        assert not described.integer_range and not described.floating_point_range
    else:
        (bounds,) = described.integer_range if ranges[0] == "int" else described.floating_point_range
        assert (bounds.from_value, bounds.to_value, bounds.step) == (ranges[1], ranges[2], 0)


def test_build_parameters_are_read_only_and_query_parameters_are_not():
    read_only = {name for name, spec in SPECS.items() if descriptor(spec).read_only}
    assert read_only == {"autostart", "scene_dir", "variant", "device", "cache_dir", "text_encoder",
                         "clip_checkpoint", *PAIRGS_NODE_PARAMETERS}


def test_settings_from_the_defaults_and_a_bad_combination():
    values = {name: spec.default for name, spec in SPECS.items()}
    settings = QuerySettings.from_values(values)
    assert settings.frame_id == "pairgs_scene" and settings.answer.min_score is None and settings.answer.margin == 0.05
    assert settings.answer.centred and not QuerySettings.from_values({**values, "centred": False}).answer.centred
    assert settings.publish == {"publish_normals": False, "publish_colored": False, "publish_labeled": False,
                                "publish_background": True}
    with pytest.raises(PairGSError, match="non-zero quaternion"):
        QuerySettings.from_values({**values, "scene_rotation": [0.0, 0.0, 0.0, 0.0]})


def test_parameter_file_lists_every_parameter_with_its_default():
    with open(ROOT / "params" / "pairgs.yaml") as handle:
        params = yaml.safe_load(handle)["/**/pairgs"]["ros__parameters"]
    assert set(params) == set(SPECS)
    for name, spec in SPECS.items():
        assert params[name] == spec.default, name
    defaults = PairGSParams()
    for name in PAIRGS_NODE_PARAMETERS:
        assert params[name] == getattr(defaults, name)


def test_user_docs_list_every_parameter_and_service():
    text = (ROOT / "docs" / "ros.md").read_text()
    for name in list(SPECS) + ["~/query", "~/status", "/diagnostics", "~/rebuild", "~/clear", "~/remove_target",
                               "~/reset_edits", "~/move_target"]:
        assert f"`{name}`" in text, name
