"""Synthetic bowsim runs for the MCAP, recorder, replay, Rerun and comparison tests.

The messages are built with the graph's own builders (``bowsim_nodes.messages``) and
serialised by rclpy, so their bytes are what the recorder gets off the wire. The signals are
an ideal Helmholtz motion (two-valued velocity at the probe point, spec §16 style), enough to
have recognisable shapes; no simulator is needed.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml
from bowsim_nodes.qos import TOPICS
from bowsim_nodes.recorder_node import offered_qos
from mcap.reader import make_reader
from mcap.records import Chunk, Message, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk
from rclpy.serialization import serialize_message

from bowsim_core.analysis.trace import helmholtz_velocity
from bowsim_core.io.mcap_io import McapRunWriter, stamp_ns
from bowsim_nodes import messages

FS = 44100.0
#: Receive time of message i of :func:`write_run`: ``RECEIVED_AT + i`` [ns] (a wall clock).
RECEIVED_AT = 1_700_000_000_000_000_000
BLOCK = 441
F0 = 146.8
L = 0.69
BETA = 0.1
PROBE = 0.2 * L


@dataclass
class Block:
    """Duck-typed SignalBlock (docs/architecture.md field names)."""

    first_sample: int
    sample_rate: float
    fields: dict

    def __getattr__(self, name):
        try:
            return self.__dict__["fields"][name]
        except KeyError as exc:
            raise AttributeError(name) from exc


def _helmholtz_displacement(t, f0, xp, v_b, beta):
    p = (t * f0) % 1.0
    v1, v2 = v_b * xp / beta, v_b * (1 - xp) / beta
    u = np.where(p < 1 - xp, v1 * p, v1 * (1 - xp) - v2 * (p - (1 - xp))) / f0
    return u - 0.5 * v1 * (1 - xp) / f0


def helmholtz_block(first: int, n: int = BLOCK, fs: float = FS, y_ratio: float = 0.3,
                    beta: float = BETA) -> Block:
    """Ideal Helmholtz motion at bow position ``beta`` sampled at ``first .. first+n`` (probe
    at ``PROBE``); ``y_ratio`` 0 is a run without dual polarisation (Y zero)."""
    t = (first + np.arange(n)) / fs
    phase = (t * F0) % 1.0
    v_b = 0.05
    vx = helmholtz_velocity(t, F0, PROBE / L, v_b, beta)
    # displacement: the exact integral of the two-valued velocity, zero mean over a period
    dx = _helmholtz_displacement(t, F0, PROBE / L, v_b, beta)
    fields = dict(
        bow_point_velocity=np.where(phase < 1 - beta, v_b, -v_b * (1 - beta) / beta),
        torsion_velocity=0.01 * np.sin(2 * np.pi * 768 * t),
        probe_displacement_x=dx, probe_displacement_y=y_ratio * np.roll(dx, 7),
        probe_velocity_x=vx, probe_velocity_y=y_ratio * np.roll(vx, 7),
        bridge_force_x=0.4 * np.sin(2 * np.pi * F0 * t), bridge_force_y=0.1 * np.cos(
            2 * np.pi * F0 * t),
        bridge_velocity_x=1e-4 * np.sin(2 * np.pi * F0 * t), bridge_velocity_y=np.zeros(n),
        friction_force=0.3 * np.ones(n), sliding_velocity=np.where(phase < 1 - beta, 0.0, -0.4),
        contact_velocity=np.where(phase < 1 - beta, v_b, -0.35),
        state=np.where(phase < 1 - beta, 0, 1).astype(np.uint8),
        effective_force=0.5 + 0.01 * np.sin(2 * np.pi * 2000 * t),
        effective_bow_velocity=np.full(n, v_b), fluctuating_force=0.01 * np.sin(
            2 * np.pi * 2000 * t),
        match_velocity=np.zeros(n), nominal_force=np.full(n, 0.5),
        nominal_bow_velocity=np.full(n, v_b), beta=np.full(n, beta))
    return Block(first, fs, fields)


def run_config_msg(run_id: str = "test-run", initial: str = ""):
    from bowsim_msgs.msg import RunConfig

    m = RunConfig(run_id=run_id, initial_condition=initial, software_version="0.1.0",
                  git_revision="abc123", body="rigid", sample_rate=88200.0,
                  output_sample_rate=FS, block_size=BLOCK,
                  parameters_yaml="string:\n  f0: 146.8\n", gesture_source="script:test",
                  data_files=["bowsim_core/data/body_modes_synthetic_v1.csv"],
                  data_file_sha256=["0" * 64])
    return m


CONFIG_TYPE = "bowsim_msgs/msg/RunConfig"


def config_definition(change: str) -> str:
    """The installed ``RunConfig`` definition as another version of bowsim would have it:
    ``"older"`` without ``initial_condition``, ``"newer"`` with a ``float64 future_field`` after
    it."""
    from bowsim_core.io.mcap_io import message_definition

    text = message_definition(CONFIG_TYPE)
    root, sep, deps = text.partition("\n" + "=" * 80 + "\n")
    if change == "older":
        root = root.replace("string initial_condition\n", "")
    else:
        root = root.rstrip("\n") + "\nfloat64 future_field\n"
    assert root != text.partition("\n" + "=" * 80 + "\n")[0]
    return root + sep + deps


def write_config_version(path, change: str, stamp_ns: int = 0) -> dict:
    """An MCAP with one ``/sim/config`` message written by ``mcap_ros2`` with
    :func:`config_definition` (``change``), with summary; returns the message's fields."""
    from mcap_ros2.writer import Writer

    msg = run_config_msg("old-run")
    fields = {k: getattr(msg, k) for k in msg.get_fields_and_field_types() if k != "header"}
    fields["header"] = {"stamp": {"sec": stamp_ns // 1_000_000_000,
                                  "nanosec": stamp_ns % 1_000_000_000}, "frame_id": "simulator"}
    fields.pop("initial_condition")
    if change == "newer":
        fields["initial_condition"], fields["future_field"] = "rest", 2.5
    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef(CONFIG_TYPE, config_definition(change))
        w.write_message("/sim/config", schema, fields, log_time=stamp_ns + 1,
                        publish_time=stamp_ns)
        w.finish()
    return fields


def label_msg(end: int, code: int = 0):
    from bowsim_core.model.states import REGIMES

    @dataclass
    class Lab:
        regime: str
        code: int
        window_start: int
        window_end: int
        q: float = 1.0
        k: float = 1.0
        d: float = 0.1
        rho: float = 0.95
        m: int = 0
        confidence: float = 0.9

    return messages.regime_label(Lab(REGIMES[code], code, end - 4410, end), FS)


def graph_messages(n_blocks: int, skip: tuple[int, ...] = (), *, y_ratio: float = 0.3,
                   beta=BETA, regimes=None, velocity=None, initial: str = ""):
    """``(topic, message)`` in publication order for ``n_blocks`` 10 ms blocks.

    :param beta: the bow position, one value or one per block.
    :param velocity: the bow speed per control sample (1 kHz, 10 per block; default
        0.05 m/s throughout).
    :param initial: the run configuration's ``initial_condition``.
    :param regimes: per block the regime code of the label ending with it (None: no label);
        default: none for the first 10 blocks, helmholtz up to half way, multiple slip after.
    """
    betas = np.broadcast_to(np.asarray(beta, dtype=np.float64), (n_blocks,))
    if regimes is None:
        regimes = [None if k < 10 else 0 if k < n_blocks // 2 else 1 for k in range(n_blocks)]
    v_b = np.full(10 * n_blocks, 0.05) if velocity is None else np.asarray(velocity, float)
    out = [("/sim/config", run_config_msg(initial=initial))]
    last_code = None
    for k in range(n_blocks):
        if k in skip:
            continue
        first = k * BLOCK
        blk = helmholtz_block(first, y_ratio=y_ratio, beta=float(betas[k]))
        stamp = messages.sample_time_ns(first, FS)
        out.append(("/clock", messages.clock_msg(stamp)))
        out.append(("/gesture/controls", messages.bow_control(
            stamp, 10 * k, 1000.0, np.full(10, 0.5), v_b[10 * k:10 * k + 10],
            np.full(10, betas[k]),
            "script:test")))
        out.append(("/sim/string", messages.string_block(blk, PROBE)))
        out.append(("/sim/bridge", messages.bridge_block(blk)))
        out.append(("/sim/contact", messages.contact_block(blk)))
        code = regimes[k]
        if code is not None:
            out.append(("/classifier/regime", label_msg(first + BLOCK, code)))
            if code != last_code:
                out.append(("/classifier/regime_change", label_msg(first + BLOCK, code)))
            last_code = code
    return out


def bridge_rrd(path, sent, video=None):
    """Run a ``rerun_bridge`` node in process (its own context, discovery as the environment
    says) on the ``(topic, message)`` pairs ``sent``, published in order, each bridged one
    waited for; the recording goes to ``path`` with the bridge's layout. Returns the node
    (destroyed: its end-of-run logging done)."""
    import time

    import rclpy
    import rerun as rr
    from bowsim_nodes.messages import message_class
    from bowsim_nodes.rerun_bridge_node import RerunBridgeNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from bowsim_core.views import viz

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    rec = rr.RecordingStream(viz.APPLICATION_ID, recording_id="bridge")
    rec.save(path, default_blueprint=viz.blueprint(video=() if video is None
                                                   else video.components))
    src = Node("synthetic", context=ctx)
    pubs = {t: src.create_publisher(message_class(ty), t, q) for t, (ty, q) in TOPICS.items()}
    node = RerunBridgeNode(rec, video=video, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(src)
    ex.add_node(node)
    try:
        end = time.monotonic() + 60  # a guard only: each message is waited for
        while pubs["/sim/string"].get_subscription_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        for topic, msg in sent:  # paced: wait for each bridged message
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
    return node


def write_run(output, n_blocks: int = 30, skip: tuple[int, ...] = (), *, y_ratio: float = 0.3,
              beta=BETA, regimes=None, velocity=None, initial: str = "", **kw):
    """Write a synthetic run (every bowsim topic, :func:`graph_messages`) with
    :class:`McapRunWriter` (``kw``).

    Returns the writer and the ``(topic, cdr_bytes)`` written, in order (Fast CDR leaves
    garbage in padding, so bytes are only comparable to these exact ones, §1.9).
    """
    w = McapRunWriter(output, **kw)
    for topic, (type_name, qos) in TOPICS.items():
        if topic != "/diagnostics":  # QoS as discovery reports the contract publishers
            w.add_topic(topic, type_name, [replace(offered_qos(qos), history="unknown", depth=0)])
    sent = [(t, serialize_message(m)) for t, m in graph_messages(
        n_blocks, skip, y_ratio=y_ratio, beta=beta, regimes=regimes, velocity=velocity,
        initial=initial)]
    for i, (topic, data) in enumerate(sent):
        w.write(topic, data, receive_time=RECEIVED_AT + i)
    w.finish()
    return w, sent


#: Keys of rosbag2's version-9 bag metadata (ros-integration.md §1.5).
ROSBAG2_KEYS = ("version", "storage_identifier", "duration", "starting_time", "message_count",
                "topics_with_message_count", "compression_format", "compression_mode",
                "relative_file_paths", "files", "custom_data", "ros_distro")


def check_rosbag2_conventions(source) -> dict[str, list[dict]]:
    """Read a recording back and check it is written as rosbag2 writes MCAP (§1.1):
    ``log_time`` (receive time) non-decreasing in file order, ``publish_time`` = the stamp,
    a complete v9 ``rosbag2`` record before the first chunk and again, with the counts of
    the Statistics record, at the end; the ``bowsim`` provenance before the first chunk.

    :param source: path or bytes of a finalised file.
    :returns: every metadata record by name, in file order.
    """
    data = source if isinstance(source, bytes) else Path(source).read_bytes()
    records: dict[str, list[dict]] = {}
    before_chunks: set[str] = set()
    seen_chunk = False
    last = -1
    for rec in StreamReader(io.BytesIO(data), emit_chunks=True).records:
        if isinstance(rec, Metadata):
            records.setdefault(rec.name, []).append(dict(rec.metadata))
            if not seen_chunk:
                before_chunks.add(rec.name)
        elif isinstance(rec, Chunk):
            seen_chunk = True
            for m in breakup_chunk(rec):
                if isinstance(m, Message):
                    assert m.log_time >= last, (m.log_time, last)
                    assert m.publish_time == stamp_ns(m.data)
                    last = m.log_time
    assert {"rosbag2", "bowsim"} <= before_chunks, before_chunks
    assert len(records["rosbag2"]) >= 2
    summary = make_reader(io.BytesIO(data)).get_summary()
    stats = summary.statistics
    counts = {c.topic: stats.channel_message_counts.get(c.id, 0)
              for c in summary.channels.values()}
    bag = yaml.safe_load(records["rosbag2"][-1]["serialized_metadata"])
    assert tuple(bag) == ROSBAG2_KEYS
    assert bag["version"] == 9 and bag["storage_identifier"] == "mcap"
    assert bag["ros_distro"] == "jazzy" and bag["compression_format"] == ""
    assert bag["message_count"] == stats.message_count == sum(counts.values())
    assert bag["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert bag["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in bag["topics_with_message_count"]} == counts
    channels = {c.topic: c for c in summary.channels.values()}
    for t in bag["topics_with_message_count"]:
        meta, ch = t["topic_metadata"], channels[t["topic_metadata"]["name"]]
        assert meta["type"] == summary.schemas[ch.schema_id].name
        assert meta["serialization_format"] == "cdr"
        assert meta["offered_qos_profiles"] == yaml.safe_load(
            ch.metadata["offered_qos_profiles"])  # a sequence in v9, a string in the channel
        assert meta["type_description_hash"] == ch.metadata["topic_type_hash"]
    assert bag["files"][0]["message_count"] == stats.message_count
    assert all(isinstance(v, str) for v in bag["custom_data"].values())
    if not isinstance(source, bytes):
        assert bag["relative_file_paths"] == [os.path.basename(source)]
    return records
