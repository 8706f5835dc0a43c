"""Topic names, message types and QoS profiles of the bowsim graph (docs/architecture.md).

One table for every node, the recorder and the tests, so the contract lives in one place.
QoS choices follow shared/design/ros-integration.md section 2.4: reliable, keep-last with a
sized depth (no KEEP_ALL), continuity checked with ``first_sample``; ``/sim/config`` is latched
(TRANSIENT_LOCAL), and its subscribers must ask for TRANSIENT_LOCAL too.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _reliable(depth: int, durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


CONTROLS_QOS = _reliable(100)
SIGNAL_QOS = _reliable(100)
CONFIG_QOS = _reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
REGIME_QOS = _reliable(50)
REGIME_CHANGE_QOS = _reliable(10)
CLOCK_QOS = _reliable(10)
DIAGNOSTICS_QOS = _reliable(10)

CONTROLS_TOPIC = "/gesture/controls"
STRING_TOPIC = "/sim/string"
BRIDGE_TOPIC = "/sim/bridge"
CONTACT_TOPIC = "/sim/contact"
CONFIG_TOPIC = "/sim/config"
REGIME_TOPIC = "/classifier/regime"
REGIME_CHANGE_TOPIC = "/classifier/regime_change"
CLOCK_TOPIC = "/clock"
DIAGNOSTICS_TOPIC = "/diagnostics"
RESET_SERVICE = "/simulator/reset"

# topic -> (type string "pkg/msg/Type", QoS profile)
TOPICS: dict[str, tuple[str, QoSProfile]] = {
    CONTROLS_TOPIC: ("bowsim_msgs/msg/BowControl", CONTROLS_QOS),
    STRING_TOPIC: ("bowsim_msgs/msg/StringBlock", SIGNAL_QOS),
    BRIDGE_TOPIC: ("bowsim_msgs/msg/BridgeBlock", SIGNAL_QOS),
    CONTACT_TOPIC: ("bowsim_msgs/msg/ContactBlock", SIGNAL_QOS),
    CONFIG_TOPIC: ("bowsim_msgs/msg/RunConfig", CONFIG_QOS),
    REGIME_TOPIC: ("bowsim_msgs/msg/RegimeLabel", REGIME_QOS),
    REGIME_CHANGE_TOPIC: ("bowsim_msgs/msg/RegimeLabel", REGIME_CHANGE_QOS),
    CLOCK_TOPIC: ("rosgraph_msgs/msg/Clock", CLOCK_QOS),
    DIAGNOSTICS_TOPIC: ("diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS),
}
