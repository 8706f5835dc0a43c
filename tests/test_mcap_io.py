"""MCAP round trips in memory (ros-integration.md §1.14): every record field, rosbag2's schema
text, QoS YAML, type hash, log/publish times, statistics, the rosbag2 and provenance records;
damaged files and recovery."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
from bowsim_nodes.qos import TOPICS  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Chunk  # noqa: E402
from mcap.stream_reader import StreamReader, breakup_chunk  # noqa: E402
from mcap_fixtures import (  # noqa: E402
    BLOCK,
    FS,
    RECEIVED_AT,
    check_rosbag2_conventions,
    config_definition,
    helmholtz_block,
    write_config_version,
    write_run,
)
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from bowsim_core.errors import DataFileError  # noqa: E402
from bowsim_core.io import mcap_io  # noqa: E402

SEP = "\n" + "=" * 80 + "\nMSG: "


def share_msg(type_name: str) -> str:
    pkg, _, name = type_name.split("/")
    for prefix in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep):
        p = Path(prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if p.is_file():
            return p.read_bytes().decode()
    raise AssertionError(f"{type_name} not installed")


HEADER_DEPS = [("std_msgs/Header", "std_msgs/msg/Header"),
               ("builtin_interfaces/Time", "builtin_interfaces/msg/Time")]
# rosbag2 order: dependencies sorted per level, depth first, each once (§1.2)
EXPECTED_DEPS = {
    "bowsim_msgs/msg/BowControl": HEADER_DEPS,
    "bowsim_msgs/msg/StringBlock": HEADER_DEPS,
    "bowsim_msgs/msg/BridgeBlock": HEADER_DEPS,
    "bowsim_msgs/msg/ContactBlock": HEADER_DEPS,
    "bowsim_msgs/msg/RunConfig": HEADER_DEPS,
    "bowsim_msgs/msg/RegimeLabel": HEADER_DEPS,
    "rosgraph_msgs/msg/Clock": [("builtin_interfaces/Time", "builtin_interfaces/msg/Time")],
    "diagnostic_msgs/msg/DiagnosticArray": [
        ("diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/msg/DiagnosticStatus"),
        ("diagnostic_msgs/KeyValue", "diagnostic_msgs/msg/KeyValue"),
    ] + HEADER_DEPS,
}


@pytest.mark.parametrize("type_name", sorted(EXPECTED_DEPS))
def test_schema_text_follows_rosbag2_rules(type_name):
    expected = share_msg(type_name) + "".join(
        SEP + ref + "\n" + share_msg(full) for ref, full in EXPECTED_DEPS[type_name])
    assert mcap_io.message_definition(type_name) == expected


def test_type_hash_from_share_json():
    for type_name in EXPECTED_DEPS:
        h = mcap_io.topic_type_hash(type_name)
        assert h.startswith("RIHS01_") and len(h) == 7 + 64
    assert mcap_io.topic_type_hash("bowsim_msgs/msg/BridgeBlock") != mcap_io.topic_type_hash(
        "bowsim_msgs/msg/StringBlock")


def test_qos_yaml_is_v9_list_without_anchors():
    profiles = [mcap_io.OfferedQos(),
                mcap_io.OfferedQos(history="keep_last", depth=1, durability="transient_local",
                                   deadline=(0, 0))]
    text = mcap_io.offered_qos_yaml(profiles)
    assert "&" not in text and "*" not in text
    parsed = yaml.safe_load(text)
    assert isinstance(parsed, list) and len(parsed) == 2
    assert parsed[0] == {
        "history": "unknown", "depth": 0, "reliability": "reliable", "durability": "volatile",
        "deadline": {"sec": 9223372036, "nsec": 854775807},
        "lifespan": {"sec": 9223372036, "nsec": 854775807}, "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
        "avoid_ros_namespace_conventions": False}
    assert parsed[1]["durability"] == "transient_local" and parsed[1]["deadline"] == {
        "sec": 0, "nsec": 0}
    assert yaml.safe_load(mcap_io.offered_qos_yaml([])) == []
    assert mcap_io.OfferedQos.duration_from_ns(2**63 - 1) == mcap_io.INFINITE_DURATION
    with pytest.raises(ValueError, match="reliability"):
        mcap_io.OfferedQos(reliability="sometimes")


@pytest.fixture(scope="module")
def run_bytes():
    buf = io.BytesIO()
    w, sent = write_run(buf, n_blocks=30, skip=(17,))
    return buf.getvalue(), w, sent


def test_round_trip_every_field(run_bytes):
    data, w, sent = run_bytes
    r = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
    header = r.get_header()
    assert header.profile == "ros2" and header.library.startswith("bowsim-recorder/")
    summary = r.get_summary()
    # schemas: pkg/msg/Type names, ros2msg, rosbag2 text; one per type
    names = sorted(s.name for s in summary.schemas.values())
    assert names == sorted({t for t, _ in TOPICS.values() if t != "diagnostic_msgs/msg/"
                            "DiagnosticArray"})
    for s in summary.schemas.values():
        assert s.encoding == "ros2msg"
        assert s.data.decode() == mcap_io.message_definition(s.name)
    # channels: cdr, fully qualified, QoS list, hash
    for c in summary.channels.values():
        assert c.message_encoding == "cdr" and c.topic.startswith("/")
        assert isinstance(yaml.safe_load(c.metadata["offered_qos_profiles"]), list)
        assert c.metadata["topic_type_hash"] == mcap_io.topic_type_hash(
            summary.schemas[c.schema_id].name)
    # statistics: counts per channel equal what was sent
    st = summary.statistics
    assert st.message_count == len(sent)
    by_topic = {c.topic: st.channel_message_counts[c.id] for c in summary.channels.values()}
    for topic in by_topic:
        assert by_topic[topic] == sum(1 for t, _ in sent if t == topic)
    assert st.schema_count == len(summary.schemas) and st.chunk_count == len(summary.chunk_indexes)
    assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    # messages: bytes unchanged, log_time = receive time, publish_time = the header stamp
    got = list(r.iter_decoded_messages(log_time_order=False))
    assert [(c.topic, m.data) for _, c, m, _ in got] == sent
    for i, (_schema, c, m, dec) in enumerate(got):
        assert m.log_time == RECEIVED_AT + i and m.sequence == 0
        stamp = dec.clock if c.topic == "/clock" else dec.header.stamp
        assert m.publish_time == stamp.sec * 10**9 + stamp.nanosec
    assert (st.message_start_time, st.message_end_time) == (RECEIVED_AT,
                                                            RECEIVED_AT + len(sent) - 1)
    # provenance at open, counters at close
    meta = {m.name: m.metadata for m in r.iter_metadata()}
    prov = meta["bowsim"]
    assert prov["software_version"] == "0.1.0" and prov["git_revision"]
    versions = json.loads(prov["software_versions"])
    assert versions["bowsim"] == "0.1.0" and versions["mcap"] == "1.6.0"
    end = json.loads(meta["bowsim_run_end"]["topics"])
    assert end["/sim/bridge"]["gaps"] == 1 and meta["bowsim_run_end"]["dropped_blocks"] == "4"
    assert w.topics["/sim/bridge"].dropped_blocks == 1 and w.dropped_blocks == 4  # 4 block topics


def test_rosbag2_record_at_open_and_close(run_bytes):
    data, w, sent = run_bytes
    records = check_rosbag2_conventions(data)
    assert [r["software_version"] for r in records["bowsim"]] == ["0.1.0"]
    opened, closed = (yaml.safe_load(r["serialized_metadata"]) for r in records["rosbag2"])
    assert opened["message_count"] == 0 and opened["topics_with_message_count"] == []
    assert closed["message_count"] == len(sent)
    bridge = next(t for t in closed["topics_with_message_count"]
                  if t["topic_metadata"]["name"] == "/sim/bridge")
    assert bridge["message_count"] == 29
    assert bridge["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert closed["custom_data"]["git_revision"] == w.provenance["git_revision"]


def test_provenance_is_on_disk_from_the_start(tmp_path):
    """Before any message (as after a kill -9 early in a run), the file holds the header, the
    rosbag2 record and the provenance; a grown provenance is written at once."""
    path = tmp_path / "run.mcap"
    w = mcap_io.McapRunWriter(path, provenance={"gesture_files": '["g.yaml"]'})
    head = path.read_bytes()
    w.update_provenance({"run_id": "r1"})
    w.update_provenance({"run_id": "r1"})  # unchanged: not written again
    grown = path.read_bytes()
    recs = []
    with pytest.raises(Exception):  # noqa: B017,PT011 (no footer yet: reading runs off the end)
        for rec in StreamReader(io.BytesIO(grown)).records:
            recs += [rec] if type(rec).__name__ == "Metadata" else []
    assert [r.name for r in recs] == ["rosbag2", "bowsim", "bowsim"]
    assert recs[1].metadata["gesture_files"] == '["g.yaml"]' and len(grown) > len(head)
    assert recs[2].metadata["run_id"] == "r1"
    rep = mcap_io.recover(path, tmp_path / "fixed.mcap")
    assert rep.messages == 0 and rep.truncated_at is not None
    with mcap_io.RunReader(tmp_path / "fixed.mcap") as r:
        meta = r.metadata()
        assert meta["bowsim"]["run_id"] == "r1" and meta["bowsim"]["gesture_files"]
        assert yaml.safe_load(meta["rosbag2"]["serialized_metadata"])["message_count"] == 0
    w.finish()


def _same(ours, *refs):
    """Our decoded value equals the mcap_ros2 and rclpy values (recursively)."""
    if isinstance(ours, np.ndarray):
        for r in refs:  # uint8[] comes back as bytes from mcap_ros2
            ref = np.frombuffer(r, np.uint8) if isinstance(r, bytes) else np.asarray(r)
            np.testing.assert_array_equal(ours, ref)
    elif isinstance(ours, dict):
        for k, v in ours.items():
            _same(v, *(getattr(r, k) for r in refs))
    elif isinstance(ours, list):
        for r in refs:
            assert len(r) == len(ours)
        for i, v in enumerate(ours):
            _same(v, *(r[i] for r in refs))
    else:
        for r in refs:
            assert ours == r


def test_cdr_decoder_matches_rclpy_and_mcap_ros2(run_bytes):
    data, _, _ = run_bytes
    r = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
    seen = set()
    for schema, c, m, ref in r.iter_decoded_messages():
        if c.topic in seen:
            continue
        seen.add(c.topic)
        ours = mcap_io.CdrDecoder(schema.name).decode(m.data)
        assert list(ours) == [f for f in _msg_class(schema.name).get_fields_and_field_types()]
        _same(ours, ref, deserialize_message(m.data, _msg_class(schema.name)))
    assert len(seen) == 8


def _msg_class(type_name):
    import importlib

    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def test_reader_arrays_contiguous_with_gaps(run_bytes):
    data, _, _ = run_bytes
    with mcap_io.RunReader(io.BytesIO(data)) as r:
        s = r.signals("/sim/string")
        assert s.sample_rate == FS and s.first_sample == 0 and s.n_samples == 30 * BLOCK
        assert s.gaps == [mcap_io.Gap(17 * BLOCK, BLOCK)]
        assert not s.valid[17 * BLOCK:18 * BLOCK].any() and s.valid.sum() == 29 * BLOCK
        ref = helmholtz_block(5 * BLOCK).probe_velocity_x
        x = s.signals["probe_velocity_x"]
        assert x.flags.c_contiguous and x.dtype == np.float64
        np.testing.assert_array_equal(x[5 * BLOCK:6 * BLOCK], ref)
        assert np.isnan(x[17 * BLOCK:18 * BLOCK]).all()
        np.testing.assert_array_equal(s.block_values["probe_position"], 0.2 * 0.69)
        c = r.signals("/sim/contact")
        assert c.signals["state"].dtype == np.uint8 and c.signals["state"][17 * BLOCK] == 0
        g = r.signals("/gesture/controls")
        assert g.sample_rate == 1000.0 and g.n_samples == 300 and len(g.gaps) == 1
        lab = r.table("/classifier/regime")
        assert list(np.unique(lab["regime"])) == [0, 1]
        assert (lab["publish_time"] == lab["stamp_ns"]).all()
        assert r.message_count("/sim/bridge") == 29
        with pytest.raises(DataFileError, match="no topic"):
            r.signals("/nope")
        with pytest.raises(DataFileError, match="not a block topic"):
            r.signals("/classifier/regime")


def test_message_log_reads_live_messages_as_the_reader_reads_the_file(run_bytes):
    data, _, _ = run_bytes
    with mcap_io.RunReader(io.BytesIO(data)) as r:
        types = r.topics
        log = mcap_io.MessageLog({t: types[t] for t in ("/sim/string", "/classifier/regime")},
                                 fields={"/sim/string": ("probe_velocity_x",)})
        for t, m in r.iter_raw():
            log.add(t, mcap_io.CdrDecoder(types[t]).decode(m.data))  # others are ignored
        s, live = r.signals("/sim/string"), log.signals("/sim/string")
        assert list(live.signals) == ["probe_velocity_x"]  # only the field kept
        np.testing.assert_array_equal(live.signals["probe_velocity_x"],
                                      s.signals["probe_velocity_x"])  # the gap NaN too
        assert live.gaps == s.gaps and (live.valid == s.valid).all()
        np.testing.assert_array_equal(live.block_values["probe_position"],
                                      s.block_values["probe_position"])
        tab, live_tab = r.table("/classifier/regime"), log.table("/classifier/regime")
        assert set(live_tab) == set(tab) - {"log_time", "publish_time"}
        for k, v in live_tab.items():
            np.testing.assert_array_equal(v, tab[k])
        assert log.message_count("/classifier/regime") == r.message_count("/classifier/regime")
        assert log.message_count("/sim/bridge") == 0


def test_log_time_strictly_increasing_in_file_order():
    from bowsim_nodes import messages

    buf = io.BytesIO()
    w = mcap_io.McapRunWriter(buf)
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    data = serialize_message(messages.clock_msg(5))
    times = [w.write("/clock", data, receive_time=t) for t in (100, 100, 100, 50, 200)]
    assert times == [100, 101, 102, 103, 200]  # a still clock: +1 ns; one going back: counted
    assert w.topics["/clock"].log_time_adjusted == 1
    with pytest.raises(ValueError, match="fully qualified"):
        w.add_topic("clock2", "rosgraph_msgs/msg/Clock")
    w.finish()
    w.finish()  # idempotent
    with pytest.raises(ValueError, match="after finish"):
        w.write("/clock", serialize_message(messages.clock_msg(9)))


def test_publish_time_is_the_stamp_of_any_clock():
    from diagnostic_msgs.msg import DiagnosticArray

    from bowsim_nodes import messages

    buf = io.BytesIO()
    w = mcap_io.McapRunWriter(buf)
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    w.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    diag = DiagnosticArray()
    diag.header.stamp = messages.time_msg(1_797_000_000 * 10**9)  # a wall-clock stamp
    w.write("/clock", serialize_message(messages.clock_msg(250_000_000)), receive_time=10)
    w.write("/diagnostics", serialize_message(diag), receive_time=20)
    w.finish()
    buf.seek(0)
    with mcap_io.RunReader(buf) as r:
        got = [(m.log_time, m.publish_time) for _, m in r.iter_raw()]
        assert got == [(10, 250_000_000), (20, 1_797_000_000 * 10**9)]
        assert (r.summary.statistics.message_start_time,
                r.summary.statistics.message_end_time) == (10, 20)


def _chunks_with_end_offsets(data: bytes):
    f = io.BytesIO(data)
    out = []
    for rec in StreamReader(f, emit_chunks=True).records:
        if isinstance(rec, Chunk):
            out.append((f.tell(), sum(1 for x in breakup_chunk(rec) if type(x).__name__
                                       == "Message")))
    return out


@pytest.fixture(scope="module")
def chunked_run():
    buf = io.BytesIO()
    write_run(buf, n_blocks=60, chunk_size=64 * 1024)
    return buf.getvalue()


def test_truncated_file_gives_clear_error_and_recovery_keeps_complete_chunks(chunked_run):
    data = chunked_run
    chunks = _chunks_with_end_offsets(data)
    assert len(chunks) >= 6
    cut = len(data) // 2
    bad = data[:cut]
    with pytest.raises(DataFileError, match="not a complete MCAP file.*bowsim recover"):
        mcap_io.RunReader(io.BytesIO(bad))
    out = io.BytesIO()
    rep = mcap_io.recover(io.BytesIO(bad), out)
    expected = sum(n for end, n in chunks if end <= cut)
    assert rep.messages == expected > 0 and rep.truncated_at is not None
    assert rep.chunks == sum(1 for end, _ in chunks if end <= cut)
    out.seek(0)
    with mcap_io.RunReader(out) as r:
        assert r.summary.statistics.message_count == expected
        assert r.metadata()["bowsim_recovery"]["messages"] == str(expected)
        assert r.metadata()["bowsim"]["software_version"] == "0.1.0"  # written at open
        assert r.signals("/sim/bridge").gaps == []
        assert "offered_qos_profiles" in r.channel("/sim/bridge").metadata


def test_corrupt_chunk_is_dropped_by_recovery(chunked_run):
    data = bytearray(chunked_run)
    chunks = _chunks_with_end_offsets(bytes(data))
    end2, n2 = chunks[2]
    data[end2 - 100] ^= 0xFF  # inside the compressed records of chunk 2
    total = sum(n for _, n in chunks)
    rep = mcap_io.recover(io.BytesIO(bytes(data)), out := io.BytesIO())
    assert rep.bad_chunks == 1 and rep.messages == total - n2
    out.seek(0)
    with mcap_io.RunReader(out) as r:
        assert len(r.signals("/sim/bridge").gaps) >= 1


def test_not_mcap_and_empty_recovery_errors(tmp_path):
    with pytest.raises(DataFileError, match="not an MCAP file"):
        mcap_io.recover(io.BytesIO(b"hello world, not mcap"), io.BytesIO())
    with pytest.raises(DataFileError, match="no complete chunk with messages and no metadata"):
        mcap_io.recover(io.BytesIO(b"\x89MCAP0\r\n\x01\x00"), io.BytesIO())
    p = tmp_path / "x.mcap"
    p.write_bytes(b"garbage")
    with pytest.raises(DataFileError, match="not a complete MCAP file"):
        mcap_io.RunReader(p)


def test_recover_cli(tmp_path, chunked_run):
    from bowsim_core.cli import main

    src = tmp_path / "run.mcap"
    src.write_bytes(chunked_run[: len(chunked_run) * 2 // 3])
    assert main(["recover", str(src), "-o", str(tmp_path / "fixed.mcap")]) == 0
    assert mcap_io.RunReader(tmp_path / "fixed.mcap").message_count("/sim/string") > 0
    records = check_rosbag2_conventions(tmp_path / "fixed.mcap")  # laid out like a recording
    assert records["bowsim"][-1]["software_version"] == "0.1.0"
    (tmp_path / "junk.mcap").write_bytes(b"junk")
    assert main(["recover", str(tmp_path / "junk.mcap"), "-o", str(tmp_path / "f2.mcap")]) == 1


@pytest.mark.parametrize("change", ["older", "newer"])
def test_reader_decodes_by_the_file_schema_not_the_installed_type(tmp_path, change):
    """A RunConfig recorded by another version of bowsim_msgs (a field fewer or one more) is
    read by its own schema, field for field."""
    path = tmp_path / f"{change}.mcap"
    sent = write_config_version(path, change)
    with mcap_io.RunReader(path) as r:
        (got,) = r.messages("/sim/config")
        assert r.definition("/sim/config") == config_definition(change)
    assert ("initial_condition" in got) == (change == "newer")
    if change == "newer":
        assert (got["initial_condition"], got["future_field"]) == ("rest", 2.5)
    for k, v in sent.items():
        assert got[k] == (list(v) if isinstance(v, list) else v), k
    # the installed layout reads the older bytes wrongly: this is what the schema is for
    if change == "older":
        with open(path, "rb") as f:
            data = next(make_reader(f).iter_messages())[2].data
        with pytest.raises(DataFileError, match="malformed CDR"):
            mcap_io.CdrDecoder("bowsim_msgs/msg/RunConfig").decode(data)


def test_malformed_schema_sections_are_named():
    with pytest.raises(DataFileError, match="section header"):
        mcap_io.CdrDecoder("bowsim_msgs/msg/RunConfig", "string a\n" + "=" * 80 + "\nMSX: x/Y\n")
    with pytest.raises(DataFileError, match="no 'MSG: std_msgs/msg/Header' section"):
        mcap_io.CdrDecoder("bowsim_msgs/msg/RunConfig", "std_msgs/Header header\nstring a\n")
