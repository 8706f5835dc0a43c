"""Classifier node: regime labels of the live signal stream (spec §14, sliding windows).

It pairs ``/sim/bridge`` and ``/sim/contact`` blocks by ``first_sample``, feeds F_br,X, the
contact state, β, v_b and F_nom to ``bowsim_core.analysis.classifier.StreamingClassifier`` (a lifted
or stopped bow is ``free``, spec §14 step 0) and publishes one ``RegimeLabel`` per window
(``window_s`` long, every ``hop_s``) on ``/classifier/regime``, plus the label on
``/classifier/regime_change`` whenever the regime differs from the previous window's. f0, f_c
and Z0 come from the latched ``/sim/config``.

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/classifier_node.py`).
"""

from __future__ import annotations

import collections

from bowsim_msgs.msg import BridgeBlock, ContactBlock, RegimeLabel, RunConfig
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from bowsim_core.analysis import classifier
from bowsim_core.analysis.classifier import StreamingClassifier
from bowsim_core.model.params import ModelParams
from bowsim_nodes import descriptors, handshake, messages, qos, spin

PENDING_MAX = 64
"""Blocks kept while waiting for their partner on the other topic."""


class ClassifierNode(Node):
    """Labels the oscillation regime of every window of the simulator's output."""

    def __init__(self, **kwargs):
        super().__init__("classifier", **kwargs)
        self.window_s = descriptors.declare(self, "window_s", 0.1, "analysis window length",
                                            "s", 0.01, 10.0, read_only=True)
        self.hop_s = descriptors.declare(self, "hop_s", 0.01, "hop between windows", "s",
                                         1e-4, 10.0, read_only=True)
        self.sc: StreamingClassifier | None = None
        self.config: RunConfig | None = None
        self._pending: dict[int, dict] = {}
        self._last_first = -1
        self._first_first = -1  # first_sample of the first block classified in this run
        self._previous: str | None = None
        self.counters = collections.Counter()
        self.regimes = collections.Counter()
        self.pub_regime = self.create_publisher(RegimeLabel, qos.REGIME_TOPIC, qos.REGIME_QOS)
        self.pub_change = self.create_publisher(RegimeLabel, qos.REGIME_CHANGE_TOPIC,
                                                qos.REGIME_CHANGE_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                              qos.DIAGNOSTICS_QOS)
        self.handshake = handshake.Handshake(self, {qos.REGIME_TOPIC: self.pub_regime,
                                                    qos.REGIME_CHANGE_TOPIC: self.pub_change})
        self._held: list[tuple[object, RegimeLabel]] = []  # (publisher, label) until matched
        self.release_timer = None if self.handshake.done else self.create_timer(
            0.05, self._release, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_subscription(RunConfig, qos.CONFIG_TOPIC, self._on_config, qos.CONFIG_QOS)
        self.create_subscription(BridgeBlock, qos.BRIDGE_TOPIC, self._on_bridge, qos.SIGNAL_QOS)
        self.create_subscription(ContactBlock, qos.CONTACT_TOPIC, self._on_contact,
                                 qos.SIGNAL_QOS)
        self.diag_timer = self.create_timer(1.0, self._diagnostics,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        # the numba code now: loading it at the first block stalled a classifier process for
        # longer than the reader's 100-block history lasts against a fast-mode simulator
        classifier.warm_up()

    def _on_config(self, msg: RunConfig) -> None:
        self.config = msg
        try:  # the run's string (the model's defaults where the YAML is silent)
            string = ModelParams.from_yaml(msg.parameters_yaml or "{}").string
            self.sc = StreamingClassifier(msg.output_sample_rate, string.f0,
                                          msg.lowpass_cutoff_hz, self.window_s, self.hop_s,
                                          Z0=string.Z0)
        except (TypeError, ValueError) as exc:  # ParameterError, DataFileError
            self.sc = None
            self.counters["bad_configs"] += 1
            self.get_logger().error(f"cannot classify run {msg.run_id!r}: {exc}")
        self._pending.clear()
        self._last_first = self._first_first = -1
        self._previous = None
        self.counters["configs"] += 1

    def _on_bridge(self, msg: BridgeBlock) -> None:
        self._store(msg.first_sample, msg.sample_rate, "bridge", messages.view(msg.force_x))

    def _on_contact(self, msg: ContactBlock) -> None:
        self._store(msg.first_sample, msg.sample_rate, "contact",
                    (messages.view(msg.state, dtype="uint8"), messages.view(msg.beta),
                     messages.view(msg.nominal_bow_velocity), messages.view(msg.nominal_force)))

    def _store(self, first: int, rate: float, kind: str, data) -> None:
        entry = self._pending.setdefault(first, {})
        entry[kind] = data
        if len(entry) == 2:
            del self._pending[first]
            self._classify(first, rate, entry["bridge"], *entry["contact"])
        while len(self._pending) > PENDING_MAX:
            self._pending.pop(next(iter(self._pending)))
            self.counters["unpaired_blocks"] += 1

    def _classify(self, first: int, rate: float, force_x, state, beta, v_b, F_nom) -> None:
        if self.sc is None:
            self.counters["blocks_before_config"] += 1
            return
        if first < self._last_first or rate != self.sc.fs:  # the simulation restarted
            self.counters["restarts"] += 1
            self.get_logger().info(f"simulation restarted at sample {first}")
            self.sc.reset()
            self._previous = None
            self._first_first = -1
        if self._first_first < 0:
            self._first_first = first
        self._last_first = first
        self.counters["blocks"] += 1
        try:
            labels = self.sc.push(first, force_x, state, beta, v_b, F_nom)
        except ValueError as exc:  # e.g. a foreign publisher's beta outside (0, 0.5)
            self.counters["rejected_blocks"] += 1
            self.get_logger().warning(f"block at sample {first} not classified: {exc}",
                                      throttle_duration_sec=1.0)
            self.sc.reset()
            return
        for label in labels:
            if label.regime == "unknown" and label.window_end < label.window_start:
                continue  # a restart, handled above
            if label.regime == "unknown":
                self.counters["gaps"] += 1
                self.counters["gap_samples"] += label.window_end - label.window_start
                self.get_logger().warning(
                    f"gap in the signal stream: expected sample {label.window_start}, got "
                    f"{label.window_end} ({label.window_end - label.window_start} samples "
                    "lost); published as 'unknown', classification restarts")
            msg = messages.regime_label(label, rate)
            self._publish(self.pub_regime, msg)
            self.regimes[label.regime] += 1
            if label.regime != self._previous:
                self._publish(self.pub_change, msg)
                self.counters["changes"] += 1
                self.get_logger().info(
                    f"regime {label.regime} in the window ending at t = "
                    f"{label.window_end / rate:.3f} s (q = {label.q:.3f}, k = {label.k:.2f}, "
                    f"d = {label.d:.3f}, confidence {label.confidence:.2f})")
                self._previous = label.regime

    def _publish(self, pub, msg: RegimeLabel) -> None:
        """Publish a label, or hold it until the handshake is done (order kept)."""
        self._held.append((pub, msg))
        self._release()

    def _release(self) -> None:
        """Publish the held labels once the ``wait_for`` nodes are matched."""
        if not self.handshake.ready():
            return
        for pub, msg in self._held:
            pub.publish(msg)
        self._held.clear()
        if self.release_timer is not None:
            self.release_timer.cancel()

    def _diagnostics(self) -> None:
        c = self.counters
        values = {"blocks": c["blocks"], "gaps": c["gaps"], "gap_samples": c["gap_samples"],
                  "restarts": c["restarts"], "unpaired_blocks": c["unpaired_blocks"],
                  "rejected_blocks": c["rejected_blocks"], "bad_configs": c["bad_configs"],
                  "blocks_before_config": c["blocks_before_config"], "changes": c["changes"],
                  "current_regime": self._previous or "none",
                  "first_block_sample": self._first_first, "last_block_sample": self._last_first,
                  "run_id": self.config.run_id if self.config else "none"}
        values.update({f"windows.{k}": v for k, v in sorted(self.regimes.items())})
        level = DiagnosticStatus.WARN if c["gaps"] or c["unpaired_blocks"] else \
            DiagnosticStatus.OK
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [messages.diagnostic_status(
            "bowsim/classifier", level, "data lost (see gaps)" if level != DiagnosticStatus.OK
            else "ok", values)]
        self.pub_diag.publish(msg)


def main(args=None) -> int:
    """Entry point of ``ros2 run bowsim_nodes classifier``."""
    return spin.run([ClassifierNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
