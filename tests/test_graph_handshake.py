"""The start-up handshake and the run's accounting, in-process (issue 14 items 1-3).

* The simulator and the gesture hold their first data until the ``wait_for`` nodes are matched
  (bowsim_nodes.handshake), and name who is missing after the timeout.
* The simulator counts lost (``sequence`` jumps) and late control messages.
* The bringup records every topic from first_sample 0 to the last block and prints the summary
  line; the recorder counts a missing start and a missing end.
"""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros

from bowsim_msgs.msg import BowControl, BridgeBlock, ContactBlock, StringBlock  # noqa: E402
from bowsim_nodes.classifier_node import ClassifierNode  # noqa: E402
from bowsim_nodes.gesture_node import GestureNode  # noqa: E402
from bowsim_nodes.recorder_node import RecorderNode  # noqa: E402
from bowsim_nodes.simulator_node import SimulatorNode  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from bowsim_core.io.mcap_io import RunReader  # noqa: E402
from bowsim_nodes import bringup, messages, qos  # noqa: E402

FS_OUT = 44100


def p(**values):
    return [Parameter(k, value=v) for k, v in values.items()]


class Late(Node):
    """A node that subscribes to the signal topics (the simulator waits for it by name)."""

    def __init__(self, **kwargs):
        super().__init__("late", **kwargs)
        self.blocks: list[int] = []
        types = {qos.STRING_TOPIC: StringBlock, qos.BRIDGE_TOPIC: BridgeBlock,
                 qos.CONTACT_TOPIC: ContactBlock}
        for topic, msg_type in types.items():
            self.create_subscription(msg_type, topic, lambda m, t=topic: t == qos.CONTACT_TOPIC
                                     and self.blocks.append(m.first_sample), qos.SIGNAL_QOS)


def test_subscriptions_table_matches_the_nodes(ros_context, tmp_path):
    import rerun as rr
    from bowsim_nodes.rerun_bridge_node import RerunBridgeNode

    nodes = [SimulatorNode(context=ros_context, parameter_overrides=p(mode="fast")),
             GestureNode(context=ros_context), ClassifierNode(context=ros_context),
             RecorderNode(context=ros_context, parameter_overrides=p(
                 output=str(tmp_path / "r.mcap"))),
             RerunBridgeNode(rr.RecordingStream("bowsim_test"), context=ros_context)]
    try:
        for node in nodes:
            assert {s.topic_name for s in node.subscriptions} == set(
                qos.SUBSCRIBES[node.get_name()]), node.get_name()
    finally:
        for node in reversed(nodes):
            node.destroy_node()


def test_simulator_waits_for_the_named_nodes_then_starts_at_sample_0(executor, ros_context,
                                                                     spin):
    sim = SimulatorNode(context=ros_context, parameter_overrides=p(
        mode="fast", **{"features.body": "rigid", "wait_for": "late", "gesture_timeout_s": 0.0}))
    executor.add_node(sim)
    spin(executor, lambda: False, 0.5)
    assert sim.counters["published"] == 0 and not sim.handshake.done
    assert sim.handshake.missing() == [f"late on {t}" for t in qos.SIGNAL_TOPICS]
    late = Late(context=ros_context)
    executor.add_node(late)
    assert spin(executor, lambda: len(late.blocks) >= 2, 10.0)
    assert late.blocks[:2] == [0, sim.block_size]  # nothing went out before it was matched
    assert sim.handshake.missing_at_start == []


def test_handshake_timeout_names_who_is_missing(executor, ros_context, spin):
    sim = SimulatorNode(context=ros_context, parameter_overrides=p(
        mode="fast", **{"features.body": "rigid", "wait_for": "recorder, classifier",
                        "wait_for_timeout_s": 0.3, "gesture_timeout_s": 0.0}))
    executor.add_node(sim)
    executor.add_node(ClassifierNode(context=ros_context))
    assert spin(executor, lambda: sim.counters["published"] >= 1, 10.0)
    missing = sim.handshake.missing_at_start
    assert missing == [f"recorder on {t}" for t in (
        qos.STRING_TOPIC, qos.BRIDGE_TOPIC, qos.CONTACT_TOPIC, qos.CONFIG_TOPIC, qos.CLOCK_TOPIC,
        qos.DIAGNOSTICS_TOPIC)]  # the classifier was there
    assert sim.status_values()["wait_for_missing"] == ", ".join(missing)


def test_classifier_holds_its_labels_until_the_named_node_is_matched(executor, ros_context,
                                                                     spin):
    from test_nodes_graph import Probe

    # the classifier first, as in the bringup: it then has the run's config before a block
    classifier = ClassifierNode(context=ros_context, parameter_overrides=p(wait_for="probe"))
    sim = SimulatorNode(context=ros_context, parameter_overrides=p(
        mode="fast", **{"features.body": "rigid", "duration_s": 0.3, "gesture_timeout_s": 0.0}))
    for node in (classifier, sim):
        executor.add_node(node)
    assert spin(executor, lambda: classifier.counters["blocks"] == 3, 30.0), (
        classifier.counters, sim.counters)
    assert len(classifier._held) > 0  # labels of the whole run, held
    probe = Probe(context=ros_context)
    executor.add_node(probe)
    assert spin(executor, lambda: len(probe.labels) == 21, 10.0), (  # windows to 0.3 s
        [m.window_end_sample for m in probe.labels], classifier.handshake.missing(),
        len(classifier._held))
    assert [m.window_end_sample for m in probe.labels] == list(range(4410, 3 * 4410 + 1, 441))
    assert probe.changes and probe.changes[0].window_end_sample == 4410


def test_controls_lost_and_late_are_counted(executor, ros_context, spin):
    sim = SimulatorNode(context=ros_context, parameter_overrides=p(
        mode="fast", **{"features.body": "rigid", "gesture_timeout_s": 0.2}))
    source = Node("source", context=ros_context)
    pub = source.create_publisher(BowControl, qos.CONTROLS_TOPIC, qos.CONTROLS_QOS)
    for node in (sim, source):
        executor.add_node(node)
    assert spin(executor, lambda: sim.counters["published"] >= 3, 10.0)  # past sample 0 now

    def send(sequence: int, stamp_ns: int) -> None:
        received = sim.counters["controls_received"]
        pub.publish(messages.bow_control(stamp_ns, 0, 1000.0, [0.4] * 10, [0.05] * 10,
                                         [0.1] * 10, "test", sequence=sequence))
        assert spin(executor, lambda: sim.counters["controls_received"] > received, 5.0)

    ahead = messages.sample_time_ns(sim.n + 100 * sim.n_step, sim.fs)
    send(2, ahead)  # the first message seen: 0 and 1 were lost before it
    send(3, ahead + 10_000_000)
    send(6, ahead + 20_000_000)  # 4 and 5 lost
    assert sim.counters["controls_lost"] == 4 and sim.counters["controls_late"] == 0
    send(0, ahead)  # a step back: a new stream, nothing lost
    assert sim.counters["controls_lost"] == 4 and sim.counters["control_streams"] == 1
    send(1, 0)  # stamped at sample 0, long computed
    assert sim.counters["controls_late"] == 1
    values = sim.status_values()
    assert (values["controls_lost"], values["controls_late"]) == (4, 1)


def test_bringup_records_every_topic_from_sample_0_and_prints_the_summary(
        tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    out = tmp_path / "run.mcap"
    code = bringup.main(["--gesture", "crescendo_wedge.yaml", "--mode", "fast", "--duration",
                         "0.5", "--features", "body=rigid", "--record", "on", "--output",
                         str(out), "--strict"])
    line = capfd.readouterr().out.strip().splitlines()[-1]
    assert code == 0, line
    assert line == ("bowsim run: blocks simulated 5, published 5, recorded 5, lost 0; "
                    "overruns 0; controls lost 0")
    with RunReader(out) as r:
        assert set(r.topics) == set(qos.TOPICS)
        for topic in qos.SIGNAL_TOPICS:
            s = r.signals(topic)
            assert s.first_sample == 0 and s.gaps == [] and s.n_samples == 5 * 4410, topic
        controls = r.messages(qos.CONTROLS_TOPIC)
        assert [m["sequence"] for m in controls] == list(range(len(controls)))
        assert controls[0]["first_sample"] == 0
        labels = r.messages(qos.REGIME_TOPIC)
        assert [m["window_end_sample"] for m in labels] == list(range(4410, 5 * 4410 + 1, 441))
        prov = r.metadata()["bowsim"]
        assert prov["simulator.controls_lost"] == "0" and prov["simulator.run_finished"] == "True"


def test_recorder_counts_a_missing_start_and_a_missing_end():
    import io

    import numpy as np
    from rclpy.serialization import serialize_message

    from bowsim_core.io.mcap_io import McapRunWriter
    from bowsim_nodes import summary

    class Blk:
        sample_rate = float(FS_OUT)

    writer = McapRunWriter(io.BytesIO())
    writer.add_topic(qos.BRIDGE_TOPIC, "bowsim_msgs/msg/BridgeBlock")
    for first in (882, 1323, 1764):  # the first block recorded starts at 882: 0 and 441 missing
        blk = Blk()
        blk.first_sample = first
        for name in messages.BRIDGE_FIELDS:
            setattr(blk, name, np.zeros(441))
        writer.write(qos.BRIDGE_TOPIC, serialize_message(messages.bridge_block(blk)))
    st = writer.topics[qos.BRIDGE_TOPIC]
    assert (st.gaps, st.missing_samples, st.dropped_blocks) == (1, 882, 2)
    st.count_missing_end(441 * 7, 441)  # the simulator published blocks 0 to 6
    assert (st.gaps, st.missing_samples, st.dropped_blocks) == (2, 882 + 882, 4)
    writer.finish()
    run = summary.from_status({"blocks_simulated": 7, "blocks_published": 7,
                               "run_finished": "True"},
                              {t: st for t in qos.SIGNAL_TOPICS})
    assert run.line() == ("bowsim run: blocks simulated 7, published 7, recorded 3, lost 4; "
                          "overruns 0; controls lost 0")
    assert run.exit_code(strict=True) == 1 and run.exit_code(strict=False) == 0
