"""Rerun: an .rrd converted from a run (and one logged message by message, as the bridge does)
reads back with the expected entities, sample counts, timelines and values."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")
import rerun as rr  # noqa: E402
from mcap_fixtures import BLOCK, FS, helmholtz_block, write_run  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

from bowsim_core import viz  # noqa: E402
from bowsim_core.errors import DataFileError  # noqa: E402
from bowsim_core.mcap_io import RunReader  # noqa: E402

N_BLOCKS, SKIP = 40, (25,)
SIGNAL_ENTITIES = {s.entity for s in viz.SERIES if not s.entity.startswith("/gesture")}
GESTURE_ENTITIES = {s.entity for s in viz.SERIES if s.entity.startswith("/gesture")}


@pytest.fixture(scope="module")
def run_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("viz") / "run.mcap"
    write_run(p, n_blocks=N_BLOCKS, skip=SKIP)
    return p


def _check(ents, labels):
    n_valid = (N_BLOCKS - len(SKIP)) * BLOCK
    assert set(ents) == SIGNAL_ENTITIES | GESTURE_ENTITIES | {
        viz.REGIME_ENTITY, viz.ORBIT, viz.CHANGES_ENTITY}
    for e in SIGNAL_ENTITIES:
        assert ents[e].rows == n_valid, e
        sample = np.sort(ents[e].timelines["sample"])
        expected = np.setdiff1d(np.arange(N_BLOCKS * BLOCK), np.arange(25 * BLOCK, 26 * BLOCK))
        np.testing.assert_array_equal(sample, expected)
        sim_ns = np.sort(ents[e].timelines["sim_time"])  # float s -> int ns truncates (§3.2)
        assert np.abs(sim_ns - expected * 1e9 / FS).max() <= 1.0
    for e in GESTURE_ENTITIES:
        assert ents[e].rows == (N_BLOCKS - len(SKIP)) * 10
    assert ents[viz.REGIME_ENTITY].rows == labels
    assert "StateChange:state" in ents[viz.REGIME_ENTITY].components
    assert ents[viz.ORBIT].rows == N_BLOCKS - len(SKIP)
    # values: F_eff and F_nom of block 3 on /contact/force, v_x v_y on /string/probe_velocity
    pv = ents["/string/probe_velocity"]
    order = np.argsort(pv.timelines["sample"], kind="stable")
    ref = helmholtz_block(3 * BLOCK)
    np.testing.assert_array_equal(pv.scalars[order][3 * BLOCK:4 * BLOCK],
                                  np.column_stack([ref.probe_velocity_x, ref.probe_velocity_y]))


def test_mcap_to_rrd_entities_and_counts(run_path, tmp_path):
    rep = viz.mcap_to_rrd(run_path, tmp_path / "run.rrd")
    with RunReader(run_path) as r:
        labels = r.message_count("/classifier/regime")
    assert rep.recording_id == "test-run" and rep.labels == labels and rep.orbits == 39
    ids, ents = viz.read_rrd(tmp_path / "run.rrd")
    assert ids == ["test-run"]
    _check(ents, labels)
    assert list(RrdReader(str(tmp_path / "run.rrd")).blueprints())  # default blueprint stored


def test_live_logging_matches_conversion(run_path, tmp_path):
    """The bridge path (one decoded message at a time) gives the same entities and rows."""
    rec = rr.RecordingStream(viz.APPLICATION_ID, recording_id="live")
    rec.save(tmp_path / "live.rrd", default_blueprint=viz.blueprint())
    log = viz.RunLogger(rec)
    with RunReader(run_path) as r:
        labels = r.message_count("/classifier/regime")
        for topic in r.topics:
            for m in r.messages(topic):
                log.log_message(topic, m)
    rec.flush()
    rec.disconnect()
    ids, ents = viz.read_rrd(tmp_path / "live.rrd")
    assert ids == ["live"] and ents[viz.CHANGES_ENTITY].rows == 2
    _check(ents, labels)


def test_decimation_and_regime_timeline(run_path, tmp_path):
    viz.mcap_to_rrd(run_path, tmp_path / "d.rrd", decimate=10)
    _, ents = viz.read_rrd(tmp_path / "d.rrd")
    kept = np.setdiff1d(np.arange(0, N_BLOCKS * BLOCK, 10), np.arange(25 * BLOCK, 26 * BLOCK))
    np.testing.assert_array_equal(np.sort(ents["/bridge/force"].timelines["sample"]), kept)
    assert ents["/gesture/beta"].rows == (N_BLOCKS - len(SKIP)) * 10
    with RunReader(run_path) as r:
        spans = viz.regime_timeline(r)
    assert [s.regime for s in spans] == ["helmholtz", "multiple_slip"]
    assert sum(s.windows for s in spans) == 29
    assert spans[0].start_s == pytest.approx(11 * BLOCK / FS)
    assert "helmholtz" in viz.format_regime_timeline(spans)
    with pytest.raises(ValueError, match="decimate"):
        viz.RunLogger(rr.RecordingStream("x"), decimate=0)


def test_rrd_cli_and_errors(run_path, tmp_path, capsys):
    from bowsim_core.cli import main

    assert main(["rrd", str(run_path), "-o", str(tmp_path / "c.rrd")]) == 0
    out = capsys.readouterr().out
    assert "regime timeline" in out and f"rerun {(tmp_path / 'c.rrd').resolve()}" in out
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(run_path.read_bytes()[:5000])
    assert main(["rrd", str(bad), "-o", str(tmp_path / "x.rrd")]) == 1
    assert "bowsim recover" in capsys.readouterr().err
    with pytest.raises(DataFileError, match="no such"):
        viz.read_rrd(tmp_path / "missing.rrd")


def test_bridge_node_logs_live_topics(tmp_path, monkeypatch):
    """The rerun_bridge node, in process with synthetic publishers, writes the same layout."""
    import time

    import rclpy
    from bowsim_nodes.qos import TOPICS
    from bowsim_nodes.recorder_node import message_class
    from bowsim_nodes.rerun_bridge_node import RerunBridgeNode
    from mcap_fixtures import graph_messages
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    rec = rr.RecordingStream(viz.APPLICATION_ID, recording_id="bridge")
    rec.save(tmp_path / "bridge.rrd", default_blueprint=viz.blueprint())
    src = Node("synthetic", context=ctx)
    pubs = {t: src.create_publisher(message_class(ty), t, q) for t, (ty, q) in TOPICS.items()}
    node = RerunBridgeNode(rec, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(src)
    ex.add_node(node)
    try:
        end = time.monotonic() + 10
        while pubs["/sim/string"].get_subscription_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        for topic, msg in graph_messages(20):  # paced: wait for each bridged message
            before = node.received.get(topic)
            pubs[topic].publish(msg)
            while (before is not None and node.received[topic] == before
                   and time.monotonic() < end):
                ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        node.destroy_node()
        src.destroy_node()
        rclpy.try_shutdown(context=ctx)
    rec.flush()
    rec.disconnect()
    _, ents = viz.read_rrd(tmp_path / "bridge.rrd")
    assert node.received["/sim/string"] == 20 and node.received["/classifier/regime"] == 10
    assert ents["/bridge/force"].rows == 20 * BLOCK and ents["/gesture/beta"].rows == 200
    assert ents[viz.ORBIT].rows == 20 and ents[viz.REGIME_ENTITY].rows == 10


def test_regime_timeline_counts_windows_in_the_right_number():
    spans = [viz.RegimeSpan("helmholtz", 0.1, 0.1, 1), viz.RegimeSpan("aperiodic", 0.11, 0.3, 20)]
    rows = viz.format_regime_timeline(spans).splitlines()[1:]
    assert rows[0].endswith("helmholtz        (1 window)")
    assert rows[1].endswith("aperiodic        (20 windows)")
