"""Parameter declaration with descriptors (ros-integration.md §2.5), shared by the nodes.

Every parameter gets a one-line description with its unit, a range where one exists, and
``read_only`` when it cannot change while the node runs. Physics checks that span several
parameters happen in each node's on-set callback; state changes only in its post-set callback.
"""

from __future__ import annotations

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


def declare(node: Node, name: str, default, description: str, unit: str = "",
            lo: float | None = None, hi: float | None = None, read_only: bool = False,
            choices: tuple[str, ...] = ()):
    """Declare ``name`` with a descriptor and return its (possibly overridden) value.

    :param default: default value; its Python type fixes the parameter type.
    :param description: what it is; ``unit`` is appended in brackets.
    :param lo: lower end of the accepted range (closed), with ``hi``.
    :param choices: accepted strings, listed in the description (checked in on-set).
    """
    text = description + (f" [{unit}]" if unit else "")
    if choices:
        text += " (one of: " + ", ".join(choices) + ")"
    if read_only:
        text += " (read-only: fixed at start)"
    desc = ParameterDescriptor(name=name, type=_TYPES[type(default)], description=text,
                               read_only=read_only)
    if lo is not None and hi is not None:
        if isinstance(default, int) and not isinstance(default, bool):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
    return node.declare_parameter(name, default, desc).value
