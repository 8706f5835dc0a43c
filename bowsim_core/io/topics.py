"""The bowsim graph's topics: names and message types, ROS-free (msgs_docs/topics/).

One table for the nodes (`bowsim_nodes.qos` adds the QoS profiles), the Rerun views
(`bowsim_core.views.viz`) and the comparison (`bowsim_core.analysis.compare`).
"""

from __future__ import annotations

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

TYPES: dict[str, str] = {
    CONTROLS_TOPIC: "bowsim_msgs/msg/BowControl",
    STRING_TOPIC: "bowsim_msgs/msg/StringBlock",
    BRIDGE_TOPIC: "bowsim_msgs/msg/BridgeBlock",
    CONTACT_TOPIC: "bowsim_msgs/msg/ContactBlock",
    CONFIG_TOPIC: "bowsim_msgs/msg/RunConfig",
    REGIME_TOPIC: "bowsim_msgs/msg/RegimeLabel",
    REGIME_CHANGE_TOPIC: "bowsim_msgs/msg/RegimeLabel",
    CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
    DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
}
"""Topic -> message type ``pkg/msg/Type``, in the contract's order."""

SIGNAL_TOPICS = (STRING_TOPIC, BRIDGE_TOPIC, CONTACT_TOPIC)
"""The simulator's block topics (``first_sample`` streams)."""
