"""ROS glue for ParamSpec: the ParameterDescriptor every node declares its parameters with."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from grasp_fce_common.param_spec import ParamSpec


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Description, choices, numeric range and read-only flag of one parameter, as `ros2 param describe` shows."""
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.low is not None and spec.high is not None:
        if spec.kind == "int":
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
        elif spec.kind == "float":
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                         step=0.0)]
        elif spec.kind == "float_list":
            d.additional_constraints = f"each item in [{spec.low}, {spec.high}]"
    if spec.length is not None:
        d.additional_constraints = (d.additional_constraints + "; " if d.additional_constraints else "") + \
            f"{spec.length} items"
    return d
