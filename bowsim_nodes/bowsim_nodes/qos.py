"""QoS profiles of the bowsim graph's topics (docs/architecture.md), over the topic table.

Names and types come from `bowsim_core.io.topics`; ``TOPICS`` adds each topic's QoS, for
every node, the recorder and the tests.
QoS choices follow shared/design/ros-integration.md section 2.4: reliable, keep-last with a
sized depth (no KEEP_ALL), continuity checked with ``first_sample``; ``/sim/config`` is latched
(TRANSIENT_LOCAL), and its subscribers must ask for TRANSIENT_LOCAL too.
"""

from __future__ import annotations

import math

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bowsim_core.gesture.controls import CONTROL_RATE_DEFAULT
from bowsim_core.io.topics import (  # noqa: F401 (the contract's names, for the nodes)
    BRIDGE_TOPIC,
    CLOCK_TOPIC,
    CONFIG_TOPIC,
    CONTACT_TOPIC,
    CONTROLS_TOPIC,
    DIAGNOSTICS_TOPIC,
    REGIME_CHANGE_TOPIC,
    REGIME_TOPIC,
    RESET_SERVICE,
    SIGNAL_TOPICS,
    STRING_TOPIC,
    TYPES,
)


def _reliable(depth: int, durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


CONTROLS_STALL_S = 3.0
"""How long the controls' history must bridge [s]: a busy subscriber's executor, or the
repair of a message lost on the way (Fast DDS's default heartbeat period of a reliable writer
is 3 s), on top of a gesture's burst of ``lead_s``."""


def controls_depth(lead_s: float, control_rate: float, samples_per_message: int) -> int:
    """Return the KEEP_LAST depth of ``/gesture/controls`` for a gesture ``lead_s`` ahead [s].

    At ``control_rate`` [Hz] with ``samples_per_message``: its burst (``lead_s`` at once at a
    start, a reset or a new script) and ``CONTROLS_STALL_S`` more.
    """
    return max(10, math.ceil((lead_s + CONTROLS_STALL_S) * control_rate / samples_per_message))


def controls_qos(depth: int) -> QoSProfile:
    """QoS of ``/gesture/controls`` with history ``depth`` (:func:`controls_depth`)."""
    return _reliable(depth)


LEAD_S_DEFAULT = 0.3
"""The gesture node's default ``lead_s`` [s]."""
SAMPLES_PER_MESSAGE_DEFAULT = 10
"""The gesture node's default ``samples_per_message``."""
CONTROLS_QOS = controls_qos(controls_depth(LEAD_S_DEFAULT, CONTROL_RATE_DEFAULT,
                                           SAMPLES_PER_MESSAGE_DEFAULT))
SIGNAL_QOS = _reliable(100)
CONFIG_QOS = _reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
REGIME_QOS = _reliable(50)
REGIME_CHANGE_QOS = _reliable(10)
CLOCK_QOS = _reliable(10)
DIAGNOSTICS_QOS = _reliable(10)

# topic -> (type string "pkg/msg/Type", QoS profile)
TOPICS: dict[str, tuple[str, QoSProfile]] = {
    topic: (TYPES[topic], qos) for topic, qos in (
        (CONTROLS_TOPIC, CONTROLS_QOS), (STRING_TOPIC, SIGNAL_QOS), (BRIDGE_TOPIC, SIGNAL_QOS),
        (CONTACT_TOPIC, SIGNAL_QOS), (CONFIG_TOPIC, CONFIG_QOS), (REGIME_TOPIC, REGIME_QOS),
        (REGIME_CHANGE_TOPIC, REGIME_CHANGE_QOS), (CLOCK_TOPIC, CLOCK_QOS),
        (DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS))}
SUBSCRIBES: dict[str, tuple[str, ...]] = {
    "simulator": (CONTROLS_TOPIC,),
    "gesture": (CLOCK_TOPIC,),
    "classifier": (CONFIG_TOPIC, BRIDGE_TOPIC, CONTACT_TOPIC),
    "recorder": tuple(TOPICS),
    "rerun_bridge": (CONTROLS_TOPIC, *SIGNAL_TOPICS, CONFIG_TOPIC, REGIME_TOPIC,
                     REGIME_CHANGE_TOPIC),
}
"""Node name -> the topics it subscribes to (what a start-up handshake waits for; a test checks
it against the nodes). Another node name is waited for on the data topics (the block topics
and ``/gesture/controls``) among the waiting node's, else on all of them
(bowsim_nodes.handshake)."""
DATA_TOPICS = (*SIGNAL_TOPICS, CONTROLS_TOPIC)

