import dataclasses

import numpy as np
import pytest

from pairgs_ros.errors import PairGSError
from pairgs_ros.params import BOOLEAN, PARAM_CONSTRAINTS, FloatList, Interval, Options, PairGSParams


def test_every_field_has_a_constraint_and_the_defaults_pass():
    assert set(PARAM_CONSTRAINTS) == {f.name for f in dataclasses.fields(PairGSParams)}
    params = PairGSParams()
    assert params.thresholds.tolist() == np.linspace(0.6, 0.99, 10).tolist()


@pytest.mark.parametrize("values, message", [
    ({"k": 10.5}, "k=10.5: expected an integer"),
    ({"levels": 2.7}, "levels=2.7: expected an integer"),
    ({"feature_level": 0.0}, "feature_level=0.0: expected an integer"),
    ({"feature_level": 4}, "feature_level=4: expected an integer in [0, 3]"),
    ({"use_contribution": "no"}, "use_contribution='no': expected true or false"),
    ({"use_contribution": 1}, "use_contribution=1: expected true or false"),
    ({"k": True}, "k=True: expected an integer"),
    ({"k": "ten"}, "k='ten': expected an integer"),
    ({"k": 0}, "k=0: expected an integer >= 1"),
    ({"theta_min": float("nan")}, "theta_min=nan: expected a finite number"),
    ({"tau_iou": 0.0}, "tau_iou=0.0: expected a number in (0, 1]"),
    ({"near": 0}, "near=0.0: expected a number > 0"),
    ({"variant": "slow"}, "variant='slow': choose one of full, fast"),
    ({"theta_min": 0.9, "theta_max": 0.8}, "need theta_min < theta_max"),
])
def test_bad_values_are_one_line_errors(values, message):
    with pytest.raises(PairGSError) as caught:
        PairGSParams(**values)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_values_are_normalised():
    params = PairGSParams(theta_min=0, k=np.int64(8), use_contribution=np.bool_(False))
    assert type(params.theta_min) is float and type(params.k) is int and params.use_contribution is False


def test_from_dict_names_unknown_parameters():
    with pytest.raises(PairGSError, match="unknown PairGS parameter.*: kk"):
        PairGSParams.from_dict({"kk": 3})


def test_constraint_kinds():
    assert Interval("int", 1).kind == "int" and Options(("a",)).kind == "str" and BOOLEAN.kind == "bool"
    assert FloatList(3).check("t", (1, 2.5, 3)) == [1.0, 2.5, 3.0]
    for bad in ([1, 2], [1, 2, float("inf")], "abc", [1, True, 2], 3.0):
        with pytest.raises(PairGSError, match="expected 3 finite numbers"):
            FloatList(3).check("t", bad)
