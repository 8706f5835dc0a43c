"""Replay: republished bytes and stamps equal the recording; a recorded graph run follows
rosbag2's MCAP conventions, keeps its provenance, and replayed into a fresh classifier
reproduces the recorded regime labels exactly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")
from bowsim_nodes.messages import message_class  # noqa: E402
from bowsim_nodes.qos import TOPICS  # noqa: E402
from bowsim_nodes.recorder_node import RecorderNode  # noqa: E402
from bowsim_nodes.replay_node import ReplayNode  # noqa: E402
from conftest import spin_until  # noqa: E402
from domain_coordinator import domain_id  # noqa: E402
from mcap_fixtures import (  # noqa: E402
    check_rosbag2_conventions,
    write_config_version,
    write_run,
)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from bowsim_core.io import mcap_io  # noqa: E402

pytestmark = pytest.mark.ros
LABEL_FIELDS = ("window_start_sample", "window_end_sample", "regime", "regime_name",
                "period_ratio", "slips_per_period", "slip_duty", "correlation", "raman_order",
                "confidence")




@pytest.fixture
def ctx(ros_context):
    return ros_context


def _params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def test_replay_reproduces_bytes_and_stamps(ctx, tmp_path):
    src = tmp_path / "src.mcap"
    _, sent = write_run(src, n_blocks=30)
    out = tmp_path / "again.mcap"
    topics = [t for t in TOPICS if t not in ("/clock", "/diagnostics")]
    rec = RecorderNode(context=ctx, parameter_overrides=_params(output=str(out), topics=topics))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec)
    rep = None
    try:
        rep = ReplayNode(context=ctx, parameter_overrides=_params(input=str(src), rate=4.0))
        ex.add_node(rep)
        t0 = time.monotonic()
        assert spin_until(ex, lambda: rep.done, timeout=30.0)
        elapsed = time.monotonic() - t0
        assert spin_until(ex, lambda: sum(s.messages for s in rec.writer.topics.values())
                          == sum(rep.published.values()), timeout=10)
    finally:
        ex.shutdown()
        rec.destroy_node()
        if rep is not None:
            rep.destroy_node()
    # 30 blocks = 0.29 s of sim time at 4x is at least ~70 ms of wall time
    assert elapsed >= 0.9 * 0.29 / 4
    with mcap_io.RunReader(src) as a, mcap_io.RunReader(out) as b:
        for topic in topics:
            ra = [(m.publish_time, m.data) for _, m in a.iter_raw([topic])]
            rb = [(m.publish_time, m.data) for _, m in b.iter_raw([topic])]
            assert rb == ra, topic  # same CDR bytes, publish_time = header stamp both times


def test_replay_loop_and_filters(ctx, tmp_path):
    src = tmp_path / "src.mcap"
    write_run(src, n_blocks=12)
    with pytest.raises(ValueError, match="not in"):
        ReplayNode(context=ctx, parameter_overrides=_params(input=str(src), topics=["/nope"]))
    rep = ReplayNode(context=ctx, parameter_overrides=_params(
        input=str(src), rate=0.0, loop=True, topics=["/sim/bridge", "/sim/config"]))
    sink = Node("sink", context=ctx)
    got = []
    sink.create_subscription(message_class(TOPICS["/sim/bridge"][0]), "/sim/bridge",
                             lambda m: got.append(m.first_sample), TOPICS["/sim/bridge"][1])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rep)
    ex.add_node(sink)
    try:
        assert spin_until(ex, lambda: rep.loops >= 2 and len(got) >= 24, timeout=20)
    finally:
        ex.shutdown()
        rep.destroy_node()
        sink.destroy_node()
    assert set(rep.published) == {"/sim/bridge", "/sim/config"}
    assert got[:13] == [441 * k for k in range(12)] + [0]  # loops restart the sample count


@pytest.mark.parametrize("change", ["older", "newer"])
def test_replay_reencodes_another_version_of_a_type(ctx, tmp_path, change):
    """A RunConfig recorded without (or with more than) today's fields reaches a subscriber
    of today's type, field for field, with the missing field at its default."""
    src = tmp_path / "config.mcap"
    sent = write_config_version(src, change)
    rep = ReplayNode(context=ctx, parameter_overrides=_params(input=str(src), rate=0.0))
    sink = Node("sink", context=ctx)
    got = []
    sink.create_subscription(message_class(TOPICS["/sim/config"][0]), "/sim/config", got.append,
                             TOPICS["/sim/config"][1])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rep)
    ex.add_node(sink)
    try:
        assert spin_until(ex, lambda: len(got) == 1, timeout=20)
    finally:
        ex.shutdown()
        rep.destroy_node()
        sink.destroy_node()
    assert set(rep._reencode) == {"/sim/config"}
    (msg,) = got
    assert msg.initial_condition == ("rest" if change == "newer" else "")
    for k, v in sent.items():
        if k not in ("header", "future_field", "initial_condition"):
            assert getattr(msg, k) == v, k
    assert msg.header.frame_id == "simulator"


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    """A real (short) recording of the graph: simulator, gesture, classifier, recorder."""
    out = tmp_path_factory.mktemp("graph") / "graph.mcap"
    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="OFF")
        proc = subprocess.run(
            [sys.executable, "-m", "bowsim_nodes.bringup", "--gesture", "crescendo_wedge.yaml",
             "--mode", "fast", "--duration", "0.6", "--record", "on", "--",
             "--ros-args", "-p", f"recorder:output:={out}"],
            env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def test_graph_recording_follows_rosbag2_and_keeps_provenance(graph_run):
    records = check_rosbag2_conventions(graph_run)
    prov = records["bowsim"][-1]
    assert prov["gesture_frame_id"] == "script:crescendo_wedge.yaml"
    assert json.loads(prov["gesture_files"])[0].endswith("crescendo_wedge.yaml")
    assert "string:" in prov["parameters_yaml"] and json.loads(prov["data_file_sha256"])
    assert prov["run_id"] and prov["git_revision"] and json.loads(prov["software_versions"])
    assert prov["initial_condition"] == "sawtooth"
    end = json.loads(records["bowsim_run_end"][-1]["topics"])
    assert end["/sim/bridge"]["messages"] > 0 and end["/sim/bridge"]["gaps"] == 0
    with mcap_io.RunReader(graph_run) as r:  # log_time: the recorder's (sim) clock at receipt
        for topic in ("/sim/bridge", "/gesture/controls"):
            stamps = [m.publish_time for _, m in r.iter_raw([topic])]
            assert stamps == sorted(stamps) and stamps[0] == 0, topic


def test_replay_into_classifier_reproduces_labels(ctx, graph_run):
    with mcap_io.RunReader(graph_run) as r:
        recorded = [tuple(m[f] for f in LABEL_FIELDS) for m in r.messages("/classifier/regime")]
        last_sample = r.signals("/sim/bridge").n_samples
    assert len(recorded) >= 40
    from bowsim_nodes.classifier_node import ClassifierNode

    clf = ClassifierNode(context=ctx, parameter_overrides=_params(use_sim_time=True))
    sink = Node("sink", context=ctx)
    got = []
    sink.create_subscription(message_class(TOPICS["/classifier/regime"][0]),
                             "/classifier/regime",
                             lambda m: got.append(tuple(getattr(m, f) for f in LABEL_FIELDS)),
                             TOPICS["/classifier/regime"][1])
    rep = ReplayNode(context=ctx, parameter_overrides=_params(
        input=str(graph_run), rate=0.0,
        exclude_topics=["/classifier/regime", "/classifier/regime_change", "/diagnostics"]))
    ex = SingleThreadedExecutor(context=ctx)
    for n in (clf, sink, rep):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: rep.done, timeout=60)
        spin_until(ex, lambda: False, timeout=0.5)
    finally:
        ex.shutdown()
        for n in (rep, sink, clf):
            n.destroy_node()
    # every recorded label comes back identically and in order (the bringup drains the graph
    # after its duration, so the recording holds the labels of every block)
    assert got == recorded
    assert all(lab[1] <= last_sample for lab in got)


def test_reencoding_rebuilds_every_contract_message_exactly():
    """The replay's re-encoder (decode by schema, build the installed type) returns each
    contract message equal to the one serialised, nested sequences and octets included."""
    from bowsim_nodes.messages import message_from_dict
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from mcap_fixtures import graph_messages
    from rclpy.serialization import serialize_message

    from bowsim_core.io.mcap_io import CdrDecoder

    sent = [(t, m) for t, m in graph_messages(12) if t in TOPICS]
    sent.append(("/diagnostics", DiagnosticArray(status=[DiagnosticStatus(
        level=b"\x01", name="simulator", values=[KeyValue(key="blocks", value="3")])])))
    assert {t for t, _ in sent} == set(TOPICS)
    for topic, msg in sent:
        decoded = CdrDecoder(TOPICS[topic][0]).decode(serialize_message(msg))
        assert message_from_dict(message_class(TOPICS[topic][0]), decoded) == msg, topic
