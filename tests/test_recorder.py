"""The recorder node: in process with synthetic publishers, and as a subprocess ended by
SIGINT / SIGTERM (valid file) or SIGKILL (recoverable file that keeps its provenance)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

pytest.importorskip("rclpy")
import rclpy  # noqa: E402
from bowsim_nodes.messages import message_class  # noqa: E402
from bowsim_nodes.qos import TOPICS  # noqa: E402
from bowsim_nodes.recorder_node import RecorderNode  # noqa: E402
from conftest import spin_until  # noqa: E402
from domain_coordinator import domain_id  # noqa: E402
from mcap_fixtures import (  # noqa: E402
    BLOCK,
    check_rosbag2_conventions,
    graph_messages,
    helmholtz_block,
    run_config_msg,
)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from bowsim_core.errors import DataFileError  # noqa: E402
from bowsim_core.io import mcap_io  # noqa: E402
from bowsim_nodes import messages  # noqa: E402

pytestmark = pytest.mark.ros




@pytest.fixture
def ctx(ros_context):
    return ros_context


def _publishers(node):
    return {t: node.create_publisher(message_class(ty), t, qos) for t, (ty, qos) in TOPICS.items()}


def test_recorder_in_process(ctx, tmp_path):
    out = tmp_path / "run.mcap"
    src = Node("synthetic", context=ctx)
    pubs = _publishers(src)
    pubs["/sim/config"].publish(run_config_msg("inproc-run"))  # latched before the recorder
    rec = RecorderNode(context=ctx, parameter_overrides=[
        rclpy.parameter.Parameter("output", value=str(out)),
        rclpy.parameter.Parameter("gesture", value="player_synthetic.yaml")])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(src)
    ex.add_node(rec)
    try:
        assert spin_until(ex, lambda: pubs["/sim/bridge"].get_subscription_count() > 0, 10.0)
        # the latched config first: its late delivery (transient local) could otherwise come
        # after the first controls, whose frame_id then writes the second provenance record
        assert spin_until(ex, lambda: "/sim/config" in rec.writer.topics, 10.0)
        msgs = [m for m in graph_messages(40) if m[0] != "/sim/config"]
        sent: dict[str, int] = {}
        for topic, msg in msgs:  # paced: the publishers keep only 10..100 messages (KEEP_LAST)
            pubs[topic].publish(msg)
            sent[topic] = sent.get(topic, 0) + 1
            assert spin_until(ex, lambda t=topic: t in rec.writer.topics
                              and rec.writer.topics[t].messages == sent[t], 10.0)
        hashes = {t: str(src.get_publishers_info_by_topic(t)[0].topic_type_hash)
                  for t in ("/sim/config", "/sim/bridge")}
    finally:
        ex.shutdown()
        rec.destroy_node()
        rec.destroy_node()  # finalising twice is harmless
        src.destroy_node()
    with mcap_io.RunReader(out) as r:
        counts = {t: r.message_count(t) for t in r.topics}
        for topic in ("/sim/string", "/sim/bridge", "/sim/contact", "/gesture/controls", "/clock"):
            assert counts[topic] == 40
        assert counts["/sim/config"] == 1 and counts["/classifier/regime_change"] == 2
        cfg_qos = yaml.safe_load(r.channel("/sim/config").metadata["offered_qos_profiles"])
        assert len(cfg_qos) == 1 and cfg_qos[0]["durability"] == "transient_local"
        assert cfg_qos[0]["reliability"] == "reliable"
        for t, h in hashes.items():
            assert r.channel(t).metadata["topic_type_hash"] == h == mcap_io.topic_type_hash(
                r.topics[t])
        s = r.signals("/sim/bridge")
        assert s.gaps == [] and s.n_samples == 40 * BLOCK
        assert (s.signals["force_x"][BLOCK:2 * BLOCK]
                == helmholtz_block(BLOCK).bridge_force_x).all()
        prov = r.metadata()["bowsim"]
        assert prov["run_id"] == "inproc-run" and prov["gesture_source"] == "script:test"
        assert prov["data_file_sha256"] == '["' + "0" * 64 + '"]'
        assert prov["gesture_frame_id"] == "script:test"  # the source the controls name
        files = json.loads(prov["gesture_files"])
        assert [os.path.basename(f) for f in files] == ["player_synthetic.yaml",
                                                        "player_synthetic.csv"]
        assert json.loads(prov["gesture_sha256"]) == [mcap_io.file_sha256(f) for f in files]
        assert json.loads(prov["recorder.topics"]) == list(TOPICS)
    records = check_rosbag2_conventions(out)
    # at open: what the recorder knows; then the run's parameters the moment /sim/config came
    assert "run_id" not in records["bowsim"][0] and "gesture_sha256" in records["bowsim"][0]
    assert records["bowsim"][1]["run_id"] == "inproc-run"


def _publish_blocks(node, ex, n):
    """Publish ``n`` blocks (paced at 1 per ms, 10x real time) and wait until the recorder's
    /diagnostics report them all."""
    from diagnostic_msgs.msg import DiagnosticArray

    recorded = [0]

    def on_diag(msg):
        for st in msg.status:
            if st.name == "bowsim/recorder":
                recorded[0] = int({kv.key: kv.value for kv in st.values}["messages"])

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    pub = node.create_publisher(message_class(TOPICS["/sim/bridge"][0]), "/sim/bridge",
                                TOPICS["/sim/bridge"][1])
    assert spin_until(ex, lambda: pub.get_subscription_count() > 0, timeout=20)
    time.sleep(0.3)  # let the reliable writer/reader handshake settle
    for k in range(n):
        pub.publish(messages.bridge_block(helmholtz_block(k * BLOCK)))
        ex.spin_once(timeout_sec=0.001)
    assert spin_until(ex, lambda: recorded[0] >= n, timeout=30), recorded


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL],
                         ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_recorder_subprocess_signal(sig, tmp_path, monkeypatch):
    out = tmp_path / "run.mcap"
    n = 300
    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   PYTHONFAULTHANDLER="1")
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        proc = subprocess.Popen(
            [sys.executable, "-m", "bowsim_nodes.recorder_node", "--ros-args",
             "-p", f"output:={out}", "-p", "topics:=['/sim/bridge']",
             "-p", "chunk_size:=65536"], env=env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        c = rclpy.Context()
        rclpy.init(context=c, domain_id=dom)
        node = Node("synthetic", context=c)
        ex = SingleThreadedExecutor(context=c)
        ex.add_node(node)
        try:
            _publish_blocks(node, ex, n)
        finally:
            proc.send_signal(sig)
            log = proc.communicate(timeout=20)[0]
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=c)
    if sig == signal.SIGKILL:
        with pytest.raises(DataFileError, match="bowsim recover"):
            mcap_io.RunReader(out)
        rep = mcap_io.recover(out, tmp_path / "fixed.mcap")
        # at most the open chunk (64 KiB, about 5 blocks) is lost
        assert n - 10 <= rep.messages <= n and rep.bad_chunks == 0, rep.summary()
        s = mcap_io.RunReader(tmp_path / "fixed.mcap").signals("/sim/bridge")
        assert s.first_sample == 0 and s.gaps == []  # complete chunks are a prefix of the run
        return
    assert proc.returncode == 0, log
    assert "Traceback" not in log, log
    with mcap_io.RunReader(out) as r:
        assert r.message_count("/sim/bridge") == n
        assert r.signals("/sim/bridge").gaps == []
    check_rosbag2_conventions(out)


def test_kill9_half_a_second_in_leaves_a_file_that_says_what_produced_it(tmp_path,
                                                                        monkeypatch):
    """kill -9 0.5 s after the recording started (real-time paced blocks): ``bowsim recover``
    gives a valid file with the provenance written at open and from /sim/config, and the
    blocks of the flushed chunks."""
    out, fixed = tmp_path / "run.mcap", tmp_path / "fixed.mcap"
    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        c = rclpy.Context()
        rclpy.init(context=c, domain_id=dom)
        node = Node("synthetic", context=c)
        ex = SingleThreadedExecutor(context=c)
        ex.add_node(node)
        pubs = {t: node.create_publisher(message_class(TOPICS[t][0]), t, TOPICS[t][1])
                for t in ("/sim/config", "/sim/bridge")}
        pubs["/sim/config"].publish(run_config_msg("killed-run"))  # latched, as the simulator
        proc = subprocess.Popen(
            [sys.executable, "-m", "bowsim_nodes.recorder_node", "--ros-args",
             "-p", f"output:={out}", "-p", "topics:=['/sim/config', '/sim/bridge']",
             "-p", "gesture:=crescendo_wedge.yaml"], env=env, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        try:
            assert spin_until(ex, lambda: pubs["/sim/bridge"].get_subscription_count() > 0,
                              timeout=60)
            t0 = time.monotonic()
            k = 0
            while time.monotonic() - t0 < 0.5:  # 10 ms blocks at real time
                if time.monotonic() - t0 >= k * 0.01:
                    pubs["/sim/bridge"].publish(messages.bridge_block(helmholtz_block(k * BLOCK)))
                    k += 1
                ex.spin_once(timeout_sec=0.001)
        finally:
            proc.kill()
            proc.wait(timeout=20)
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=c)
    with pytest.raises(DataFileError, match="bowsim recover"):
        mcap_io.RunReader(out)
    rep = mcap_io.recover(out, fixed)
    assert rep.truncated_at is not None and rep.bad_chunks == 0, rep.summary()
    records = check_rosbag2_conventions(fixed)
    prov = records["bowsim"][-1]
    assert prov["run_id"] == "killed-run" and prov["parameters_yaml"].startswith("string:")
    assert prov["gesture_files"].endswith('crescendo_wedge.yaml"]')
    assert len(json.loads(prov["gesture_sha256"])[0]) == 64
    assert prov["git_revision"] and json.loads(prov["software_versions"])["ros-rclpy"] == "7.1.6"
    assert json.loads(prov["data_file_sha256"]) == ["0" * 64]
    with mcap_io.RunReader(fixed) as r:  # flushed every 0.25 s: the blocks of 0.25-0.5 s
        if "/sim/bridge" in r.topics:    # (none if a loaded machine starved the recorder)
            assert r.message_count("/sim/bridge") <= k
            s = r.signals("/sim/bridge")
            assert s.first_sample == 0 and s.gaps == []
