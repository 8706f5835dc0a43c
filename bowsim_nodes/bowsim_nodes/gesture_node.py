"""Gesture node: publishes the bow controls (F_nom, v_b, β) on ``/gesture/controls``.

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/gesture_node.py`).
"""

from __future__ import annotations

import math

from bowsim_msgs.msg import BowControl
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from bowsim_core.gesture.controls import (
    CONTROL_RATE_DEFAULT,
    BadInputPolicy,
    ControlSanitizer,
    ControlTrack,
    constant_track,
)
from bowsim_core.gesture.script import load_gesture
from bowsim_nodes import descriptors, handshake, messages, qos, spin
from bowsim_nodes.common import POLICY_PARAMS, declare_policy, find_config, policy_from

KNOBS = ("force", "velocity", "beta")


class GestureNode(Node):
    """Publishes BowControl blocks from a script, player data or live knobs."""

    def __init__(self, **kwargs):
        super().__init__("gesture", **kwargs)
        self._script = descriptors.declare(
            self, "script", "", "gesture YAML file (script or player_data); empty = knobs")
        self._knobs = {
            "force": descriptors.declare(self, "force", 0.544, "knob: nominal bow force F_nom",
                                         "N", 0.0, 10.0),
            "velocity": descriptors.declare(self, "velocity", 0.05, "knob: bow speed v_b",
                                            "m/s", -5.0, 5.0),
            "beta": descriptors.declare(self, "beta", 0.037, "knob: bow position beta = "
                                        "bow-bridge distance / string length", "1", 1e-3,
                                        0.499),
        }
        self.rate = descriptors.declare(self, "control_rate", CONTROL_RATE_DEFAULT,
                                        "control samples per second", "Hz", 1.0, 1e5,
                                        read_only=True)
        self.block = descriptors.declare(self, "samples_per_message",
                                         qos.SAMPLES_PER_MESSAGE_DEFAULT,
                                         "control samples per BowControl message", "", 1,
                                         10_000, read_only=True)
        self.lead_s = descriptors.declare(self, "lead_s", qos.LEAD_S_DEFAULT, "how far ahead "
                                          "of the simulator's sim time controls are published "
                                          "(its value at start sizes the controls' history, "
                                          "qos.controls_depth)", "s", 0.0, 1.0)
        declare_policy(self)
        values = {n: self.get_parameter(n).value for n in POLICY_PARAMS}
        self.sanitizer = ControlSanitizer(policy_from(values))
        self.track = self._load(self._script, self._knobs, self.sanitizer.policy)
        self._pending: ControlTrack | None = None
        self._sim_now_ns = 0
        self._origin_ns: int | None = None  # sim time of gesture sample 0; None until /clock
        self._next = 0  # next gesture sample to publish
        self.published = 0
        self._final = False
        self.restarts = 0
        self.pub = self.create_publisher(BowControl, qos.CONTROLS_TOPIC, qos.controls_qos(
            qos.controls_depth(self.lead_s, self.rate, self.block)))
        self.diag_pub = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                              qos.DIAGNOSTICS_QOS)
        self.handshake = handshake.Handshake(self, {qos.CONTROLS_TOPIC: self.pub})
        self.create_subscription(ClockMsg, qos.CLOCK_TOPIC, self._on_clock, qos.CLOCK_QOS)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = min(0.005, self.block / self.rate / 2)  # wall: keeps ahead in both modes
        self.timer = self.create_timer(period, self._publish_ahead, clock=steady)
        self.diag_timer = self.create_timer(1.0, self._diagnostics, clock=steady)
        self.get_logger().info(f"gesture from {self.track.source} ({self.track.duration:.3f} s"
                               f"{', looped' if self.track.loop else ''}) at {self.rate:g} Hz")

    # -- sources -----------------------------------------------------------------------------

    def _load(self, script: str, knobs: dict, policy: BadInputPolicy) -> ControlTrack:
        if not script:
            return constant_track(knobs["force"], knobs["velocity"], knobs["beta"], self.rate,
                                  source="live:knobs")
        return load_gesture(find_config(script), self.rate, policy)

    # on-set: validation only (parses a new script so that a bad file is refused with its line)
    def _validate(self, params) -> SetParametersResult:
        changed = {p.name: p.value for p in params}
        script = changed.get("script", self._script)
        knobs = {k: changed.get(k, self._knobs[k]) for k in KNOBS}
        values = {n: changed.get(n, self.get_parameter(n).value) for n in POLICY_PARAMS}
        self._pending = None
        try:
            policy = policy_from(values)
            if ("script" in changed or (not script and changed.keys() & set(KNOBS))
                    or (script and changed.keys() & set(POLICY_PARAMS))):
                self._pending = self._load(script, knobs, policy)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # post-set: apply the accepted values
    def _apply(self, params) -> None:
        names = {p.name for p in params}
        for p in params:
            if p.name in KNOBS:
                self._knobs[p.name] = p.value
            elif p.name == "script":
                self._script = p.value
            elif p.name == "lead_s":
                self.lead_s = p.value
        if names & set(POLICY_PARAMS):
            self.sanitizer.policy = policy_from(
                {n: self.get_parameter(n).value for n in POLICY_PARAMS})
        if self._pending is not None:
            self.track, self._pending = self._pending, None
            self.get_logger().info(f"gesture now from {self.track.source}")
            if self._origin_ns is not None:  # else it starts at the first /clock
                self._restart(self._sim_now_ns)
                self._publish_ahead()

    # -- timing ------------------------------------------------------------------------------

    def _on_clock(self, msg: ClockMsg) -> None:
        now = messages.time_ns(msg.clock)
        if self._origin_ns is None:  # the first /clock: the gesture starts now
            self._restart(now)
        elif now < self._sim_now_ns:  # the simulator was reset: start the gesture again
            self.restarts += 1
            self.sanitizer.reset()
            self._restart(now)
        self._sim_now_ns = now
        self._publish_ahead()  # at once: a fast-mode simulator may be waiting for the next block

    def _restart(self, sim_ns: int) -> None:
        period_ns = 1e9 / self.rate
        self._origin_ns = int(math.ceil(sim_ns / period_ns) * period_ns)
        self._next = 0

    def _sample_ns(self, index: int) -> int:
        return self._origin_ns + round(index * 1e9 / self.rate)

    def _publish_ahead(self) -> None:
        if self._origin_ns is None:
            self.get_logger().info("waiting for the simulator's /clock", once=True)
            return
        if not self.handshake.ready():  # wait_for: the simulator and the recorder
            return
        horizon = self._sim_now_ns + round(self.lead_s * 1e9)  # integer ns: no float edge
        while self._sample_ns(self._next) <= horizon:
            force, velocity, beta = self.track.block(self._next, self.block)
            result = self.sanitizer.apply(force, velocity, beta, self.rate)
            if result.log_message:
                self.get_logger().warning(result.log_message)
            if result.accepted:
                self.pub.publish(messages.bow_control(
                    self._sample_ns(self._next), self._next, self.rate, result.force,
                    result.velocity, result.beta, self.track.source, sequence=self.published))
                self.published += 1
            self._next += self.block

    def _diagnostics(self) -> None:
        s = self.sanitizer
        bad = sum(s.counts.values()) + sum(self.track.violations.values())
        values = {"source": self.track.source, "messages_published": self.published,
                  "final": self._final,
                  "gesture_sample": self._next, "sim_time_s": f"{self._sim_now_ns / 1e9:.6f}",
                  "restarts": self.restarts, "rejected_blocks": s.rejected_blocks,
                  "clamped_blocks": s.clamped_blocks, "policy": s.policy.mode}
        values.update({f"bad_input.{k}": v for k, v in s.counts.items()})
        values.update({f"load.{k}": v for k, v in self.track.violations.items()})
        level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [messages.diagnostic_status(
            "bowsim/gesture", level, "bad control input seen" if bad else "ok", values)]
        self.diag_pub.publish(msg)


    def destroy_node(self) -> None:
        """Send the final counts, wait for the subscribers to have them, then destroy the node.

        The wait (up to 1 s each) lasts until the subscribers have every control message and the
        counts.
        """
        self._final = True  # nothing is published after these counts
        self._diagnostics()
        for pub in (self.pub, self.diag_pub):
            pub.wait_for_all_acked(Duration(seconds=1.0))
        super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run bowsim_nodes gesture``."""
    return spin.run([GestureNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
