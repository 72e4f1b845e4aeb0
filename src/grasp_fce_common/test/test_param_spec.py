"""ParamSpec: one type check and range check for every node's parameters."""

from __future__ import annotations

import math

import pytest

from grasp_fce_common.gripper import GRIPPER_PARAMS, GripperGeometry, gripper_from_parameters
from grasp_fce_common.param_spec import ParamError, ParamSpec, check_values, coerce_values, spec_table


@pytest.mark.parametrize(("spec", "value", "expected"), [
    (ParamSpec("a", 1, "int", 0, 10), 3, 3),
    (ParamSpec("b", 1.0, "float", 0.0, 10.0), 3, 3.0),
    (ParamSpec("c", True, "bool"), False, False),
    (ParamSpec("d", "x", "str", choices=("x", "y")), "y", "y"),
    (ParamSpec("e", [0.0, 0.0, 0.0], "xyz", length=3), [1, 2, 3], (1.0, 2.0, 3.0)),
    (ParamSpec("f", ["a"], "names"), ["p", "q"], ("p", "q")),
])
def test_good_values_are_coerced(spec, value, expected):
    assert spec.coerce(value) == expected
    assert spec.check(value) is None


@pytest.mark.parametrize(("spec", "value", "reason"), [
    (ParamSpec("a", 1, "int", 0, 10), 11, "a = 11 is above its maximum 10"),
    (ParamSpec("a", 1, "int", 0, 10), 2.5, "a must be an integer"),
    (ParamSpec("a", 1, "int", 0, 10), True, "a must be an integer"),
    (ParamSpec("b", 1.0, "float", 0.0, 10.0), math.nan, "b must be a finite number"),
    (ParamSpec("b", 1.0, "float", 0.0, 10.0), -1.0, "below its minimum"),
    (ParamSpec("c", True, "bool"), 1, "c must be true or false"),
    (ParamSpec("d", "x", "str", choices=("x", "y")), "z", "d must be one of x, y"),
    (ParamSpec("e", [0.0, 0.0, 0.0], "xyz", length=3), [1, 2], "e must have 3 items"),
    (ParamSpec("e", [0.0, 0.0, 0.0], "xyz", length=3), [1, "a", 2], "list of numbers"),
    (ParamSpec("f", ["a"], "names"), ["p", 1], "list of strings"),
])
def test_bad_values_are_refused_naming_the_parameter(spec, value, reason):
    with pytest.raises(ParamError, match=reason):
        spec.coerce(value)
    assert reason in spec.check(value)


def test_tables_refuse_a_name_written_twice_and_report_every_bad_value():
    with pytest.raises(ValueError, match="described twice"):
        spec_table([ParamSpec("a", 1, ""), ParamSpec("a", 2, "")])
    table = spec_table([ParamSpec("a", 1, "", 0, 5), ParamSpec("b", "x", "", choices=("x",))])
    assert len(check_values(table, {"a": 9, "b": "y"})) == 2
    assert check_values(table, {"zz": 1}, refuse_unknown=True) == ["unknown parameter(s): zz"]
    assert coerce_values(table, {"a": 2}) == {"a": 2, "b": "x"}


def test_one_gripper_type_with_its_parameters():
    names = [p.name for p in GRIPPER_PARAMS]
    assert names == ["gripper.finger_width_mm", "gripper.finger_length_mm", "gripper.opening_width_mm",
                     "gripper.finger_height_mm"]
    g = gripper_from_parameters({"gripper.finger_width_mm": 9.0})
    assert (g.g, g.l, g.w, g.h) == (9.0, 40.0, 24.0, 30.0)
    with pytest.raises(ValueError, match=r"gripper\.opening_width_mm must be a positive"):
        GripperGeometry(opening_width_mm=0.0)
    with pytest.raises(ValueError, match="unknown gripper parameter"):
        GripperGeometry.from_mapping({"finger_widht_mm": 8.0})
