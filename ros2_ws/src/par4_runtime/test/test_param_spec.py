"""ParamSpec: a value is converted to the parameter's type or refused with a ParamError naming it."""

from __future__ import annotations

import math

import pytest

from par4_description.params import ParamError
from par4_runtime.param_spec import ParamSpec, one_of, positive, validate_all

GAIN = ParamSpec("gain", 1.0, "gain [1/s]", positive)
MODE = ParamSpec("mode", "a", "mode", one_of(("a", "b")))
DEPTH = ParamSpec("depth", 10, "depth")
FLAG = ParamSpec("flag", False, "flag")
POSE = ParamSpec("pose", [], "pose")
ANY = ParamSpec("anything", None, "any type: the check decides", lambda v: None if v != "bad" else "must not be bad")


def test_values_are_converted_to_the_parameters_type():
    assert GAIN.validate(2) == 2.0 and isinstance(GAIN.validate(2), float)  # -p gain:=2
    assert POSE.validate(None) == [] and POSE.validate((1, 2)) == [1, 2]
    assert ANY.validate(3) == 3 and ANY.type is None and GAIN.type is float


@pytest.mark.parametrize(("spec", "value", "why"), [
    (GAIN, "2", "must be a number"), (GAIN, True, "must be a number"), (GAIN, -1.0, "> 0"),
    (GAIN, math.nan, "finite"), (DEPTH, 2.5, "must be an integer"), (DEPTH, True, "must be an integer"),
    (FLAG, 1, "true or false"), (MODE, 3, "must be a string"), (MODE, "c", "one of a, b"),
    (POSE, "abcd", "must be a list"), (ANY, "bad", "must not be bad"),
])
def test_bad_values_raise_one_error_type_naming_the_parameter(spec, value, why):
    _, problem = spec.problem(value)
    assert problem is not None and why in problem
    with pytest.raises(ParamError, match=f"^{spec.name}: .*{why}") as info:
        spec.validate(value)
    assert info.value.key == spec.name and repr(value) in str(info.value)


def test_validate_all_takes_defaults_and_stops_at_the_first_bad_value():
    assert validate_all((GAIN, MODE), {"gain": 3}) == {"gain": 3.0, "mode": "a"}
    with pytest.raises(ParamError, match="^mode"):
        validate_all((GAIN, MODE), {"mode": "x"})
