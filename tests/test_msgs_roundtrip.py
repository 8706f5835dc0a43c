"""Every bowsim_msgs type builds, serializes to CDR and deserializes with rclpy intact."""

from __future__ import annotations

import array
import importlib

import numpy as np
import pytest
from msgdefs import all_msgs

pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

SCALARS = {
    "float64": 0.125, "float32": 0.5, "uint64": 2**40 + 3, "uint32": 4_000_000_000,
    "uint8": 7, "int32": -5, "bool": True, "string": "β = 0.037, F = 0.544 N",
}


def value_for(typ: str, i: int):
    """A distinctive value for a field of rosidl type ``typ`` (``i`` varies it per field)."""
    if typ.startswith("sequence<"):
        inner = typ[len("sequence<"):-1]
        if inner == "double":
            return array.array("d", np.linspace(-1.0, 1.0, 441 + i).tobytes())
        if inner == "uint8":
            return array.array("B", bytes((np.arange(441 + i) % 4).astype(np.uint8)))
        if inner == "string":
            return [f"s{i}", "data/body_modes_synthetic_v1.csv"]
        raise AssertionError(f"no test value for {typ}")
    if typ == "std_msgs/Header":
        from std_msgs.msg import Header

        h = Header(frame_id=f"frame{i}")
        h.stamp.sec, h.stamp.nanosec = 12, 345_678_901
        return h
    idl = {"double": "float64", "float": "float32", "octet": "uint8", "boolean": "bool"}
    return SCALARS[idl.get(typ, typ)] if idl.get(typ, typ) in SCALARS else i


def msg_class(name: str):
    return getattr(importlib.import_module("bowsim_msgs.msg"), name)


@pytest.mark.parametrize("msgdef", all_msgs(), ids=lambda m: m.name)
def test_roundtrip(msgdef):
    cls = msg_class(msgdef.name)
    types = cls.get_fields_and_field_types()
    assert list(types) == list(msgdef.fields), "generated class and .msg disagree on fields"
    msg = cls()
    for i, (field, typ) in enumerate(types.items()):
        setattr(msg, field, value_for(typ, i))
    back = deserialize_message(serialize_message(msg), cls)
    assert back == msg
    for field in types:
        assert getattr(back, field) == getattr(msg, field), field


@pytest.mark.parametrize("msgdef", [m for m in all_msgs() if m.constants], ids=lambda m: m.name)
def test_constants(msgdef):
    cls = msg_class(msgdef.name)
    for name, (_typ, value) in msgdef.constants.items():
        assert getattr(cls, name) == int(value)


def test_constants_match_core_names():
    """The wire constants equal bowsim_core.model.states (kernels and classifier use those)."""
    from bowsim_core.model import states

    ContactBlock, RegimeLabel = msg_class("ContactBlock"), msg_class("RegimeLabel")
    for name in ("STICK", "SLIP_BACKWARD", "SLIP_FORWARD", "FREE"):
        assert getattr(ContactBlock, "STATE_" + name) == getattr(states, name)
    for code, regime in enumerate(states.REGIMES):
        assert getattr(RegimeLabel, regime.upper()) == code
