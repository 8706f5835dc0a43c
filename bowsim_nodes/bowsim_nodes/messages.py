"""Building and reading bowsim messages fast (ros-integration.md section 1.10).

Arrays go in through ``array.array.frombytes(ndarray)`` (one copy; much faster than
assigning an ndarray, whose setter copies element by element) and come out as zero-copy
``np.frombuffer`` views. Every data message is stamped with the sim time of its first sample,
``first_sample / sample_rate``, computed in integer nanoseconds.
"""

from __future__ import annotations

import array
import importlib
from collections.abc import Mapping

import numpy as np
from bowsim_msgs.msg import BowControl, BridgeBlock, ContactBlock, RegimeLabel, StringBlock
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock

# SignalBlock field -> message field, per message type (docs/architecture.md).
STRING_FIELDS = {name: name for name in (
    "bow_point_velocity", "torsion_velocity", "probe_displacement_x", "probe_displacement_y",
    "probe_velocity_x", "probe_velocity_y")}
BRIDGE_FIELDS = {"bridge_force_x": "force_x", "bridge_force_y": "force_y",
                 "bridge_velocity_x": "velocity_x", "bridge_velocity_y": "velocity_y"}
CONTACT_FIELDS = {name: name for name in (
    "friction_force", "sliding_velocity", "contact_velocity", "effective_force",
    "effective_bow_velocity", "fluctuating_force", "match_velocity", "nominal_force",
    "nominal_bow_velocity", "beta")}

_NS = 1_000_000_000


def message_class(type_name: str):
    """``pkg/msg/Type`` -> the rosidl message class (no rosidl_runtime_py here, §0)."""
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def message_from_dict(cls, values: Mapping):
    """Build a ``cls`` message from a decoded one.

    ``values`` is :class:`~bowsim_core.io.mcap_io.CdrDecoder`'s dict, perhaps of another version
    of the type: each field of ``cls`` that ``values`` has is copied (nested messages
    recursively); the others keep their defaults.
    """
    msg = cls()
    for name, kind in cls.get_fields_and_field_types().items():
        if name not in values:
            continue
        value = values[name]
        inner = kind.split("<", 1)[1].split(",")[0].rstrip(">") if kind.startswith(
            "sequence<") else kind.split("[")[0]
        if "/" in inner:
            pkg, typ = inner.split("/")
            sub = message_class(f"{pkg}/msg/{typ}")
            value = (message_from_dict(sub, value) if inner == kind
                     else [message_from_dict(sub, v) for v in value])
        elif inner == "octet":  # bytes in rclpy, integers in the decoded dict
            value = bytes([value]) if kind == "octet" else bytes(bytearray(value))
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        setattr(msg, name, value)
    return msg


def doubles(values) -> array.array:
    """Return ``values`` as an ``array('d')`` ready for a ``float64[]`` field."""
    return _packed("d", np.float64, values)


def octets(values) -> array.array:
    """Return ``values`` as an ``array('B')`` ready for a ``uint8[]`` field."""
    return _packed("B", np.uint8, values)


def _packed(typecode: str, dtype, values) -> array.array:
    out = array.array(typecode)
    out.frombytes(memoryview(np.ascontiguousarray(values, dtype=dtype)).cast("B"))  # one copy
    return out


def view(field, dtype=np.float64) -> np.ndarray:
    """Zero-copy numpy view of an array field of a received message."""
    return np.frombuffer(field, dtype=dtype)


def sample_time_ns(sample: int, sample_rate: float) -> int:
    """Sim time of sample index ``sample`` at ``sample_rate`` [Hz], in integer nanoseconds."""
    if float(sample_rate).is_integer():
        rate = int(sample_rate)
        return (int(sample) * _NS + rate // 2) // rate  # exact rounding for integral rates
    return round(int(sample) * _NS / float(sample_rate))


def time_msg(ns: int) -> Time:
    """``builtin_interfaces/Time`` for a time in integer nanoseconds (>= 0)."""
    return Time(sec=int(ns) // _NS, nanosec=int(ns) % _NS)


def time_ns(stamp: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * _NS + stamp.nanosec


def clock_msg(ns: int) -> Clock:
    """``rosgraph_msgs/Clock`` carrying sim time ``ns`` [ns]."""
    return Clock(clock=time_msg(ns))


def _signal_block(msg, blk, fields: Mapping[str, str], frame_id: str):
    msg.header.stamp = time_msg(sample_time_ns(blk.first_sample, blk.sample_rate))
    msg.header.frame_id = frame_id
    msg.first_sample = int(blk.first_sample)
    msg.sample_rate = float(blk.sample_rate)
    for src, dst in fields.items():
        setattr(msg, dst, doubles(getattr(blk, src)))
    return msg


def string_block(blk, probe_position: float) -> StringBlock:
    """StringBlock from a ``SignalBlock``; ``probe_position`` in m from the bridge."""
    msg = _signal_block(StringBlock(), blk, STRING_FIELDS, "string")
    msg.probe_position = float(probe_position)
    return msg


def bridge_block(blk) -> BridgeBlock:
    """BridgeBlock from a ``SignalBlock``."""
    return _signal_block(BridgeBlock(), blk, BRIDGE_FIELDS, "bridge")


def contact_block(blk) -> ContactBlock:
    """ContactBlock from a ``SignalBlock`` (the state array goes in as uint8)."""
    msg = _signal_block(ContactBlock(), blk, CONTACT_FIELDS, "contact")
    msg.state = octets(blk.state)
    return msg


def bow_control(stamp_ns: int, first_sample: int, control_rate: float, force, velocity, beta,
                frame_id: str, sequence: int = 0) -> BowControl:
    """BowControl block: control sample 0 at sim time ``stamp_ns`` [ns].

    :param first_sample: index of control sample 0 counted from the start of the gesture.
    :param control_rate: control samples per second [Hz].
    :param force: nominal bow force per control sample [N].
    :param velocity: bow speed per control sample [m/s].
    :param beta: bow position per control sample [1].
    :param sequence: messages the publisher sent before this one.
    """
    msg = BowControl()
    msg.header.stamp = time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.sequence = int(sequence)
    msg.first_sample = int(first_sample)
    msg.control_rate = float(control_rate)
    msg.force = doubles(force)
    msg.velocity = doubles(velocity)
    msg.beta = doubles(beta)
    return msg


def regime_label(label, sample_rate: float) -> RegimeLabel:
    """RegimeLabel from a ``bowsim_core.analysis.classifier.Label``, stamped at the window end."""
    msg = RegimeLabel()
    msg.header.stamp = time_msg(sample_time_ns(label.window_end, sample_rate))
    msg.header.frame_id = "classifier"
    msg.window_start_sample = int(label.window_start)
    msg.window_end_sample = int(label.window_end)
    msg.sample_rate = float(sample_rate)
    msg.regime = int(label.code)
    msg.regime_name = str(label.regime)
    msg.period_ratio = float(label.q)
    msg.slips_per_period = float(label.k)
    msg.slip_duty = float(label.d)
    msg.correlation = float(label.rho)
    msg.raman_order = int(label.m)
    msg.confidence = float(label.confidence)
    return msg


def diagnostic_status(name: str, level: bytes, message: str,
                      values: Mapping[str, object]) -> DiagnosticStatus:
    """DiagnosticStatus with ``values`` as strings; level is ``DiagnosticStatus.OK`` etc."""
    return DiagnosticStatus(
        level=level, name=name, message=message, hardware_id="bowsim",
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
