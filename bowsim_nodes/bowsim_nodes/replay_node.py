"""The ``replay`` node: republish a recorded run's topics, raw CDR bytes, with ``/clock``.

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/replay_node.py`).
"""

from __future__ import annotations

import time

import yaml
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from bowsim_core.io.mcap_io import CdrDecoder, RunReader, message_definition
from bowsim_nodes import spin
from bowsim_nodes.messages import clock_msg, message_class, message_from_dict
from bowsim_nodes.qos import CLOCK_QOS, CLOCK_TOPIC, DIAGNOSTICS_TOPIC, TOPICS

#: Contract topics whose header stamp is sim time (``/diagnostics`` carries each node's clock).
SIM_STAMPED = frozenset(TOPICS) - {DIAGNOSTICS_TOPIC}

#: Timer period of the pacing loop at ``rate > 0`` [s] (wall clock).
TICK_S = 0.002
#: Messages per tick at ``rate: 0`` (zero-period timer): one per executor turn, since bursts
#: overflow in-process KEEP_LAST subscribers.
FAST_BATCH = 1
#: Spinning continues this long after the last message before ``main`` exits [s].
LINGER_S = 0.5
#: Publisher depth for replayed topics without a contract entry.
DEFAULT_DEPTH = 100


def replay_qos(topic: str, offered_yaml: str) -> QoSProfile:
    """QoS for republishing ``topic``: recorded reliability/durability, contract depth."""
    try:
        offered = yaml.safe_load(offered_yaml) or []
    except yaml.YAMLError:
        offered = []
    if not offered and topic in TOPICS:  # nothing recorded: the contract QoS
        return TOPICS[topic][1]
    depth = TOPICS[topic][1].depth if topic in TOPICS else DEFAULT_DEPTH
    rel = {str(q.get("reliability")) for q in offered if isinstance(q, dict)}
    dur = {str(q.get("durability")) for q in offered if isinstance(q, dict)}
    latched = dur == {"transient_local"}
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1 if latched else depth,
        reliability=(ReliabilityPolicy.BEST_EFFORT if rel == {"best_effort"}
                     else ReliabilityPolicy.RELIABLE),
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class ReplayNode(Node):
    """Republish a recorded run (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("replay", **kwargs)
        self.declare_parameter("input", "")
        self.declare_parameter("rate", 1.0)
        self.declare_parameter("loop", False)
        self.declare_parameter("topics", [""])
        self.declare_parameter("exclude_topics", [""])
        self.declare_parameter("clock", True)
        path = str(self.get_parameter("input").value)
        self.rate = float(self.get_parameter("rate").value)
        if not path:
            raise ValueError("replay: parameter input (the .mcap to replay) is empty")
        if not self.rate >= 0:
            raise ValueError(f"replay: rate = {self.rate} is outside the allowed range [0, inf)")
        self.loop = bool(self.get_parameter("loop").value)
        self.reader = RunReader(path)
        only = [t for t in self.get_parameter("topics").value if t]
        exclude = {t for t in self.get_parameter("exclude_topics").value if t}
        self.clock_on = bool(self.get_parameter("clock").value)
        recorded = self.reader.topics
        unknown = sorted(set(only) - set(recorded))
        if unknown:
            raise ValueError(f"replay: topics {unknown} are not in {path} "
                             f"(it has {sorted(recorded)})")
        self.topics = [t for t in (only or recorded) if t not in exclude and t != CLOCK_TOPIC]
        self._pubs = {t: self.create_publisher(
            message_class(recorded[t]), t,
            replay_qos(t, self.reader.channel(t).metadata.get("offered_qos_profiles", "")))
            for t in self.topics}
        self._reencode = {t: self.reader.decoder(t) for t in self.topics
                          if self.reader.definition(t) != message_definition(recorded[t])}
        for t, dec in self._reencode.items():
            ours = CdrDecoder(recorded[t]).fields
            missing = [f for f in ours if f not in dec.fields]
            extra = [f for f in dec.fields if f not in ours]
            self.get_logger().warning(
                f"replay: {t} was recorded with another definition of {recorded[t]}; its "
                f"messages are re-encoded as the installed type (fields at their defaults: "
                f"{', '.join(missing) or 'none'}; fields dropped: {', '.join(extra) or 'none'})")
        self._clock_pub = (self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS)
                           if self.clock_on else None)
        self.published = {t: 0 for t in self.topics}
        self.loops = 0
        self.done = False
        self.finished_at = 0.0
        self._start()
        self._timer = self.create_timer(TICK_S if self.rate > 0 else 0.0, self._tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"replaying {len(self.topics)} topics of {path} at {self.rate}x"
                               f"{' in a loop' if self.loop else ''}")

    def _start(self) -> None:
        self._iter = self.reader.iter_raw(self.topics)
        self._next = next(self._iter, None)
        self._sim_ns = 0
        self._sim_ns = self._t0_sim = self._sim_time() if self._next else 0
        self._t0_wall = time.monotonic()
        self._last_clock = -1

    def _sim_time(self) -> int:
        """Sim time of the next message [ns] (see the module docstring)."""
        topic, m = self._next
        return max(self._sim_ns, m.publish_time) if topic in SIM_STAMPED else self._sim_ns

    def _tick(self) -> None:
        if self.done:
            return
        now = (time.monotonic() - self._t0_wall) * 1e9 * self.rate + self._t0_sim
        budget = FAST_BATCH if self.rate == 0 else None
        while self._next is not None and (self.rate == 0 or self._sim_time() <= now):
            topic, m = self._next
            self._sim_ns = self._sim_time()
            if self._clock_pub is not None and self._sim_ns > self._last_clock:
                self._clock_pub.publish(clock_msg(self._sim_ns))
                self._last_clock = self._sim_ns
            if topic in self._reencode:
                self._pubs[topic].publish(message_from_dict(
                    self._pubs[topic].msg_type, self._reencode[topic].decode(m.data)))
            else:
                self._pubs[topic].publish(bytes(m.data))
            self.published[topic] += 1
            self._next = next(self._iter, None)
            if budget is not None:
                budget -= 1
                if budget == 0:
                    break
        if self._next is None:
            if self.loop:
                self.loops += 1
                self._start()
            else:
                self.done = True
                self.finished_at = time.monotonic()
                self.get_logger().info(f"replay finished: {sum(self.published.values())} "
                                       "messages")

    def destroy_node(self) -> None:
        """Close the file, then destroy the node."""
        self.reader.close()
        super().destroy_node()


def main(args=None) -> int:
    """``ros2 run bowsim_nodes replay --ros-args -p input:=run.mcap -p rate:=2.0``."""
    made: list[ReplayNode] = []

    def replay_node() -> ReplayNode:
        made.append(ReplayNode())
        return made[0]

    # linger after the last message so reliable subscribers in other processes get it
    return spin.run([replay_node], args, until=lambda: bool(made) and made[0].done and (
        time.monotonic() - made[0].finished_at > LINGER_S))


if __name__ == "__main__":
    raise SystemExit(main())
