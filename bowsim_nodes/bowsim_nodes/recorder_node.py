"""The ``recorder`` node: raw CDR from the graph into one flat rosbag2-compatible ``.mcap``.

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/recorder_node.py`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bowsim_core.errors import DataFileError
from bowsim_core.gesture.script import gesture_files
from bowsim_core.io.mcap_io import (
    CdrDecoder,
    McapRunWriter,
    OfferedQos,
    file_sha256,
    provenance_from_run_config,
)
from bowsim_nodes import spin, summary
from bowsim_nodes.common import find_config
from bowsim_nodes.messages import diagnostic_status, message_class, time_msg
from bowsim_nodes.qos import (
    CONFIG_TOPIC,
    CONTROLS_TOPIC,
    DIAGNOSTICS_QOS,
    DIAGNOSTICS_TOPIC,
    SIGNAL_TOPICS,
    TOPICS,
)

#: The counts of the simulator's /diagnostics status that the recording keeps.
SIMULATOR_COUNTS = ("run_id", "run_finished", "blocks_simulated", "blocks_published",
                    "published_end_sample", "overruns", "late_blocks", "controls_received",
                    "controls_lost", "controls_late", "control_underruns", "wait_for_missing")
#: Subscription depth for recording: absorbs bursts of a fast-mode simulator (§2.4, §2.11).
RECORD_DEPTH = 1000


def offered_qos(profile: QoSProfile) -> OfferedQos:
    """Convert the rclpy QoS of one discovered publisher to the writer's v9 QoS record."""
    dur = OfferedQos.duration_from_ns
    return OfferedQos(
        history=profile.history.name.lower(), depth=int(profile.depth),
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline=dur(profile.deadline.nanoseconds), lifespan=dur(profile.lifespan.nanoseconds),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration=dur(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def _recording_qos(publishers: list[QoSProfile], default: QoSProfile | None) -> QoSProfile:
    """Return a subscriber QoS compatible with the publishers (rosbag2's adaptive rule, §1.3)."""
    if publishers:
        reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
        latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    else:
        reliable = default is None or default.reliability == ReliabilityPolicy.RELIABLE
        latched = default is not None and default.durability == DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Record the chosen topics of a run into one ``.mcap`` (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self.declare_parameter("output", f"bowsim_run_{stamp}.mcap")
        self.declare_parameter("topics", list(TOPICS))
        self.declare_parameter("compression", "zstd")
        self.declare_parameter("chunk_size", 1 << 20)
        self.declare_parameter("flush_period_s", 0.25)
        self.declare_parameter("gesture", "")
        self.declare_parameter("events_executor", False)
        self.output = Path(self.get_parameter("output").value)
        self.output.parent.mkdir(parents=True, exist_ok=True)
        wanted = [t if t.startswith("/") else "/" + t
                  for t in self.get_parameter("topics").value]
        self.writer = McapRunWriter(
            self.output, chunk_size=int(self.get_parameter("chunk_size").value),
            compression=str(self.get_parameter("compression").value),
            provenance=self._start_provenance(wanted))
        self._config_decoder = CdrDecoder(TOPICS[CONFIG_TOPIC][0])
        self._controls_decoder = CdrDecoder(TOPICS[CONTROLS_TOPIC][0])
        self._subs = {}
        self._types: dict[str, str] = {}
        self._pending = [t for t in wanted if t not in TOPICS]
        for topic in wanted:
            if topic in TOPICS:
                type_name, contract_qos = TOPICS[topic]
                self._subscribe(topic, type_name, _recording_qos([], contract_qos))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self._pending:
            self._discovery_timer = self.create_timer(0.2, self._discover, clock=steady)
        flush_s = float(self.get_parameter("flush_period_s").value)
        if flush_s > 0:
            self._flush_timer = self.create_timer(flush_s, self.writer.flush, clock=steady)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                               DIAGNOSTICS_QOS)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._watch_simulator()
        self.get_logger().info(f"recording {len(wanted)} topics to {self.output}")

    def _start_provenance(self, topics: list[str]) -> dict[str, str]:
        """Return what the recorder knows when it opens the file: its settings and the gesture."""
        prov = {f"recorder.{name}": str(self.get_parameter(name).value)
                for name in ("output", "compression", "chunk_size", "flush_period_s")}
        prov["recorder.topics"] = json.dumps(topics)
        script = str(self.get_parameter("gesture").value)
        if script:
            try:
                files = gesture_files(find_config(script))
            except DataFileError:  # the gesture node reports it; the provenance says missing
                files = [Path(script)]
            prov["gesture_files"] = json.dumps([str(f) for f in files])
            prov["gesture_sha256"] = json.dumps(
                [file_sha256(f) if f.is_file() else "missing" for f in files])
        return prov

    def _note_provenance(self, topic: str, data: bytes) -> None:
        """Note the provenance in one message (``data``, received on ``topic``).

        Run parameters and data-file hashes from /sim/config; the gesture's source from the
        controls' frame_id (written at once when new).
        """
        if topic == CONFIG_TOPIC:
            self.writer.update_provenance(
                provenance_from_run_config(self._config_decoder.decode(data)))
        elif topic == CONTROLS_TOPIC:
            head = self._controls_decoder.decode(data, max_fields=1)["header"]
            self.writer.update_provenance({"gesture_frame_id": head["frame_id"]})

    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        self._subs[topic] = self.create_subscription(
            message_class(type_name), topic, lambda data, t=topic: self._on_message(t, data),
            qos, raw=True)
        self._types[topic] = type_name

    def _discover(self) -> None:
        """Subscribe to requested non-contract topics once a publisher shows up."""
        for topic in list(self._pending):
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                self._subscribe(topic, infos[0].topic_type,
                                _recording_qos([i.qos_profile for i in infos], None))
                self._pending.remove(topic)

    def _register(self, topic: str) -> None:
        infos = [i for i in self.get_publishers_info_by_topic(topic)
                 if i.topic_type == self._types[topic]]
        type_hash = str(infos[0].topic_type_hash) if infos else None
        self.writer.add_topic(topic, self._types[topic],
                              [offered_qos(i.qos_profile) for i in infos],
                              type_hash if type_hash and type_hash.startswith("RIHS01_") else None)

    def _on_message(self, topic: str, data: bytes) -> None:
        if topic not in self.writer.topics:
            self._register(topic)
        self.writer.write(topic, data, self.get_clock().now().nanoseconds)
        self._note_provenance(topic, data)

    def _publish_diagnostics(self) -> None:
        stats = self.writer.topics
        values = {"output": str(self.output),
                  "messages": sum(s.messages for s in stats.values()),
                  "dropped_blocks": self.writer.dropped_blocks,
                  "gaps": sum(s.gaps for s in stats.values()),
                  "missing_samples": sum(s.missing_samples for s in stats.values()),
                  "resets": sum(s.resets for s in stats.values())}
        level = DiagnosticStatus.OK if not values["dropped_blocks"] else DiagnosticStatus.WARN
        msg = DiagnosticArray()
        last = max((s.last_log_time for s in stats.values()), default=0)
        msg.header.stamp = time_msg(max(last, 0))
        msg.status = [diagnostic_status("bowsim/recorder", level,
                                        "recording" if level == DiagnosticStatus.OK
                                        else "blocks lost (first_sample gaps)", values)]
        self._diag_pub.publish(msg)

    # -- the run's end: a missing end counted, the simulator's counts, the summary line --------

    def _watch_simulator(self) -> None:
        """Keep the simulator's latest ``/diagnostics`` values (its final ones at its run's end).

        They give where its last block ended, and the counts for the summary.
        """
        self.print_summary, self.strict = summary.declare(self)
        self.exit_code = 0  # of the process (spin.run), set at destroy_node
        self.simulator_status: dict[str, str] = {}

        def take(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if status.name == summary.SIMULATOR_STATUS:
                    self.simulator_status = {kv.key: kv.value for kv in status.values}

        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, take, DIAGNOSTICS_QOS)

    def _account_end(self) -> None:
        """Count the blocks published after the last recorded one as a gap; add the counts.

        The blocks are those the simulator published after the last recorded one (or all of
        them, on a signal topic that recorded nothing); the simulator's counts are added to the
        provenance.
        """
        status = self.simulator_status
        if not status:
            return
        end, block = int(status["published_end_sample"]), int(status["block_size"])
        for topic in SIGNAL_TOPICS:
            if topic in self._types:
                if topic not in self.writer.topics:
                    self._register(topic)
                self.writer.topics[topic].count_missing_end(end, block)
        self.writer.update_provenance({f"simulator.{k}": status[k] for k in SIMULATOR_COUNTS
                                       if k in status})

    def destroy_node(self) -> None:
        """Finalise the ``.mcap``, print the run's summary line if asked to, destroy the node.

        Finalising writes the summary, statistics and provenance.
        """
        self._account_end()
        self.writer.finish()
        if self.print_summary:
            run = summary.from_status(self.simulator_status, self.writer.topics)
            print(run.line(), flush=True)
            self.exit_code = run.exit_code(self.strict)
        super().destroy_node()


def main(args=None) -> int:
    """``ros2 run bowsim_nodes recorder --ros-args -p output:=run.mcap``."""
    def executor_for(nodes):
        if nodes[0].get_parameter("events_executor").value:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        return SingleThreadedExecutor()

    return spin.run([RecorderNode], args, executor_for=executor_for)


if __name__ == "__main__":
    raise SystemExit(main())
