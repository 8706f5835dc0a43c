"""MCAP files of bowsim runs in rosbag2 Jazzy's conventions (ros-integration.md section 1).

ROS-free: message definitions, type hashes and the CDR layout come from the ament share
directory (``<prefix>/share/<pkg>/msg/<Type>.{msg,json}``, found through ``AMENT_PREFIX_PATH``),
never from rclpy.

Design notes: docs/modules.md (`bowsim_core/io/mcap_io.py`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import re
import struct
import subprocess
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from importlib import metadata as _dist
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

import bowsim_core
from bowsim_core.errors import DataFileError
from bowsim_core.io.outputs import InputPath, OutputPath, atomic_output

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
PROVENANCE_RECORD = "bowsim"
RUN_END_RECORD = "bowsim_run_end"
ROSBAG2_RECORD = "rosbag2"
#: Distributions whose versions go into the provenance (the PyPI names).
VERSIONED_DISTRIBUTIONS = ("numpy", "numba", "scipy", "mcap", "mcap-ros2-support",
                           "ros-rclpy", "rerun-sdk", "pyyaml")
LIBRARY = f"bowsim-recorder/{bowsim_core.__version__}"

# ---------------------------------------------------------------------------------------------
# Message definitions (ament share lookup)

#: Primitive .msg types, as in rosbag2's local_message_definition_source.cpp.
PRIMITIVE_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string"
    .split()
)
# rosbag2's MSG_FIELD_TYPE_REGEX: the type token at the start of each line of a .msg file.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$")
_DELIMITER = "=" * 80


def _split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``(pkg, "msg", Type)``."""
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise DataFileError(
            type_name, None, "message type is not of the form 'pkg/msg/Type' or 'pkg/Type'"
        )
    return m.group(1), m.group(2) or "msg", m.group(3)


def full_type_name(type_name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (the form rosbag2 uses for schema names)."""
    pkg, ns, name = _split_type(type_name)
    return f"{pkg}/{ns}/{name}"


def _share_file(type_name: str, suffix: str) -> Path:
    """Path of ``<share>/<pkg>/<ns>/<Type><suffix>`` from the ament index."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    pkg, ns, name = _split_type(type_name)
    try:
        share = Path(get_package_share_directory(pkg))
    except (PackageNotFoundError, LookupError, KeyError, ValueError) as exc:
        raise DataFileError(
            type_name, None, f"package {pkg!r} (for type {type_name}) is not in the ament index "
            f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}); "
            "source tools/env.sh"
        ) from exc
    path = share / ns / f"{name}{suffix}"
    if not path.is_file():
        raise DataFileError(path, None, f"definition file for type {type_name} does not exist")
    return path


def _msg_text(type_name: str) -> str:
    # newline="" keeps the file byte for byte (rosbag2 embeds it unchanged)
    with open(_share_file(type_name, ".msg"), encoding="utf-8", newline="") as f:
        return f.read()


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, sorted, ``Type`` qualified by ``package``."""
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVE_TYPES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    r"""Concatenated ``ros2msg`` definition of ``type_name``, as rosbag2 Jazzy writes it.

    The root ``.msg`` file comes first, unchanged; then each dependency once (depth first,
    sorted within a level) as ``"\n" + 80 '=' + "\nMSG: pkg/Type\n" + its text``
    (ros-integration.md §1.2).

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    """
    seen: set[str] = set()

    def append(t: str, depth: int) -> str:
        if depth <= 0:
            raise DataFileError(type_name, None, "recursion too deep resolving the definition")
        text = _msg_text(t)
        out = text
        for dep in _msg_dependencies(text, _split_type(t)[0]):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{_DELIMITER}\nMSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(type_name, 50)


def topic_type_hash(type_name: str) -> str:
    """RIHS01 type hash from ``share/<pkg>/msg/<Type>.json`` (ros-integration.md §1.4)."""
    path = _share_file(type_name, ".json")
    try:
        doc = json.loads(path.read_text())
        want = full_type_name(type_name)
        for entry in doc["type_hashes"]:
            if entry["type_name"] == want:
                return str(entry["hash_string"])
        return str(doc["type_hashes"][0]["hash_string"])
    except (KeyError, IndexError, ValueError) as exc:
        raise DataFileError(path, None, f"no type_hashes[].hash_string entry ({exc})") from exc


# ---------------------------------------------------------------------------------------------
# QoS (channel metadata offered_qos_profiles)

#: "Infinite" duration as rosbag2 writes it (INT64_MAX ns).
INFINITE_DURATION = (9223372036, 854775807)
_HISTORY = ("keep_last", "keep_all", "system_default", "unknown")
_RELIABILITY = ("reliable", "best_effort", "system_default", "best_available", "unknown")
_DURABILITY = ("volatile", "transient_local", "system_default", "best_available", "unknown")
_LIVELINESS = ("automatic", "manual_by_topic", "system_default", "best_available", "unknown")


@dataclass(frozen=True)
class OfferedQos:
    """QoS offered by one publisher, in rosbag2's v9 vocabulary.

    Durations are ``(sec, nsec)``; :data:`INFINITE_DURATION` is "infinite", ``(0, 0)``
    "unspecified". Defaults are what discovery reports for a Fast DDS publisher (§1.3).
    """

    history: str = "unknown"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: tuple[int, int] = INFINITE_DURATION
    lifespan: tuple[int, int] = INFINITE_DURATION
    liveliness: str = "automatic"
    liveliness_lease_duration: tuple[int, int] = INFINITE_DURATION
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        """Validate the policy names and the depth."""
        for name, allowed in (("history", _HISTORY), ("reliability", _RELIABILITY),
                              ("durability", _DURABILITY), ("liveliness", _LIVELINESS)):
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"QoS {name} = {value!r} is not one of {allowed}")
        if self.depth < 0:
            raise ValueError(f"QoS depth = {self.depth} is outside the allowed range [0, inf)")

    @staticmethod
    def duration_from_ns(ns: int) -> tuple[int, int]:
        """Nanoseconds -> ``(sec, nsec)``; INT64_MAX ns gives :data:`INFINITE_DURATION`."""
        return int(ns) // 1_000_000_000, int(ns) % 1_000_000_000


def offered_qos_yaml(profiles: Sequence[OfferedQos]) -> str:
    """``offered_qos_profiles`` channel metadata: a YAML sequence, one entry per publisher.

    Jazzy v9 form (policies as strings), formatted directly so there are no YAML anchors;
    an empty sequence is ``[]`` (§1.3).
    """
    if not profiles:
        return "[]"

    def dur(name: str, d: tuple[int, int]) -> str:
        return f"  {name}:\n    sec: {int(d[0])}\n    nsec: {int(d[1])}\n"

    out = []
    for q in profiles:
        out.append(
            f"- history: {q.history}\n"
            f"  depth: {int(q.depth)}\n"
            f"  reliability: {q.reliability}\n"
            f"  durability: {q.durability}\n"
            + dur("deadline", q.deadline)
            + dur("lifespan", q.lifespan)
            + f"  liveliness: {q.liveliness}\n"
            + dur("liveliness_lease_duration", q.liveliness_lease_duration)
            + f"  avoid_ros_namespace_conventions: "
            f"{'true' if q.avoid_ros_namespace_conventions else 'false'}"
        )
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# CDR decoding from the .msg layout (XCDR1 little endian, as rmw_fastrtps writes)

_PRIM_DTYPE = {
    "bool": "?", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1",
    "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4",
    "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8",
}
_PRIM_STRUCT = {
    "bool": "?", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "<h",
    "uint16": "<H", "int32": "<i", "uint32": "<I", "int64": "<q", "uint64": "<Q",
    "float32": "<f", "float64": "<d",
}
_FIELD_LINE = re.compile(r"^(\S+)\s+([A-Za-z][A-Za-z0-9_]*)(\s*=)?")
_TYPE_TOKEN = re.compile(r"^([A-Za-z0-9_/]+)(?:<=\d+)?(?:\[(<=)?(\d*)\])?$")


@dataclass(frozen=True)
class _Field:
    name: str
    base: str          # primitive name, "string", or a full message type pkg/msg/Type
    kind: str          # "scalar", "sequence" (variable or bounded) or "array" (fixed length)
    length: int = 0    # fixed array length


def split_definition(type_name: str, definition: str) -> dict[str, str]:
    """Return the ``.msg`` texts of a concatenated ``ros2msg`` definition.

    The definition is an MCAP schema's data, in :func:`message_definition`'s format; the result
    maps full type name -> text, ``type_name`` first.

    :raises DataFileError: a section header is not ``MSG: pkg/Type``.
    """
    root, *sections = definition.split(f"\n{_DELIMITER}\n")
    texts = {full_type_name(type_name): root}
    for section in sections:
        head, _, text = section.partition("\n")
        if not head.startswith("MSG: "):
            raise DataFileError(type_name, None, f"malformed schema: section header {head!r}, "
                                "expected 'MSG: pkg/Type'")
        texts[full_type_name(head[5:].strip())] = text
    return texts


def _parse_fields(type_name: str, text: str) -> list[_Field]:
    pkg = _split_type(type_name)[0]
    fields = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD_LINE.match(line)
        if not m:
            raise DataFileError(type_name, None, f"cannot parse definition line {raw!r}")
        if m.group(3):  # constant: TYPE NAME=value
            continue
        t = _TYPE_TOKEN.match(m.group(1))
        if not t:
            raise DataFileError(type_name, None, f"cannot parse field type {m.group(1)!r}")
        base = t.group(1)
        if base not in PRIMITIVE_TYPES and base != "wstring":
            base = full_type_name(base if "/" in base else f"{pkg}/{base}")
        if "[" not in m.group(1):
            kind, n = "scalar", 0
        elif t.group(3) and not t.group(2):
            kind, n = "array", int(t.group(3))
        else:
            kind, n = "sequence", 0
        fields.append(_Field(m.group(2), base, kind, n))
    return fields


def _layouts(type_name: str, texts: dict[str, str] | None) -> dict[str, list[_Field]]:
    """Return the fields of ``type_name`` and of every message type it contains.

    They come from ``texts`` (:func:`split_definition`) or, without them, the installed
    definitions.
    """
    out: dict[str, list[_Field]] = {}

    def add(t: str) -> None:
        if texts is None:
            text = _msg_text(t)
        elif t in texts:
            text = texts[t]
        else:
            raise DataFileError(type_name, None, f"malformed schema: no 'MSG: {t}' section")
        out[t] = _parse_fields(t, text)
        for f in out[t]:
            if f.base not in PRIMITIVE_TYPES and f.base not in out:
                add(f.base)

    add(type_name)
    return out


class CdrDecoder:
    """Decode CDR bytes of one message type into a dict (nested messages as dicts).

    Primitive arrays come back as read-only numpy views into the message bytes
    (``np.frombuffer``); strings as ``str``. Only little-endian CDR (``00 01``) is accepted.

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :param definition: the ``ros2msg`` definition the bytes were written with (an MCAP
        schema's data), so that a file recorded with an older or newer version of a type is
        read by its own layout; default: the installed definition.
    """

    _cache: dict[tuple[str, str | None], dict[str, list[_Field]]] = {}

    def __init__(self, type_name: str, definition: str | None = None):
        self.type_name = full_type_name(type_name)
        key = (self.type_name, definition)
        if key not in self._cache:
            self._cache[key] = _layouts(self.type_name, None if definition is None
                                        else split_definition(self.type_name, definition))
        self._types = self._cache[key]

    @property
    def layout(self) -> list[_Field]:
        """Top-level fields, in wire order."""
        return self._types[self.type_name]

    @property
    def fields(self) -> list[str]:
        """Top-level field names, in wire order."""
        return [f.name for f in self.layout]

    def decode(self, data: bytes | memoryview, max_fields: int | None = None) -> dict[str, Any]:
        """Decode one message; ``max_fields`` stops after that many top-level fields."""
        if len(data) < 4 or data[1] != 1:
            raise DataFileError(
                self.type_name, None, f"not little-endian CDR (encapsulation "
                f"{bytes(data[:4]).hex() or 'missing'})"
            )
        try:
            out, _ = self._decode(self.type_name, data, 4, max_fields)
        except (struct.error, ValueError, IndexError) as exc:
            raise DataFileError(self.type_name, None, f"malformed CDR message ({exc})") from exc
        return out

    def _decode(self, type_name: str, buf, off: int, max_fields: int | None = None):
        out: dict[str, Any] = {}
        for i, f in enumerate(self._types[type_name]):
            if max_fields is not None and i >= max_fields:
                break
            if f.kind == "scalar":
                out[f.name], off = self._one(f.base, buf, off)
                continue
            if f.kind == "array":
                n = f.length
            else:
                off = _align(off, 4)
                (n,) = struct.unpack_from("<I", buf, off)
                off += 4
            if f.base in _PRIM_DTYPE:
                dt = np.dtype(_PRIM_DTYPE[f.base])
                if n:
                    off = _align(off, dt.itemsize)
                if off + n * dt.itemsize > len(buf):
                    raise ValueError(f"field {f.name}: {n} elements run past the end")
                out[f.name] = np.frombuffer(buf, dt, n, off)
                off += n * dt.itemsize
            else:
                items = []
                for _ in range(n):
                    v, off = self._one(f.base, buf, off)
                    items.append(v)
                out[f.name] = items
        return out, off

    def _one(self, base: str, buf, off: int):
        if base == "string":
            off = _align(off, 4)
            (n,) = struct.unpack_from("<I", buf, off)
            off += 4
            if off + n > len(buf):
                raise ValueError(f"string of {n} bytes runs past the end")
            s = bytes(buf[off:off + max(n - 1, 0)]).decode("utf-8")
            return s, off + n
        if base in _PRIM_STRUCT:
            fmt = _PRIM_STRUCT[base]
            size = struct.calcsize(fmt)
            off = _align(off, size)
            return struct.unpack_from(fmt, buf, off)[0], off + size
        return self._decode(base, buf, off)


def _align(off: int, n: int) -> int:
    """Align ``off`` (absolute, including the 4-byte encapsulation header) to ``n`` bytes."""
    rel = off - 4
    return 4 + ((rel + n - 1) // n) * n


def stamp_ns(data: bytes | memoryview) -> int:
    """``header.stamp`` (or a leading ``builtin_interfaces/Time``) of CDR bytes, in ns."""
    sec, nsec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nsec


def _stamp_first(type_name: str) -> bool:
    """Return True if the type's first field is a std_msgs/Header or a builtin_interfaces/Time."""
    fields = CdrDecoder(type_name).layout
    return bool(fields) and fields[0].kind == "scalar" and fields[0].base in (
        "std_msgs/msg/Header", "builtin_interfaces/msg/Time")


def _block_fields(type_name: str) -> tuple[int, str] | None:
    """For a block type (first_sample + *rate + arrays): (fields up to the first array, rate)."""
    fields = CdrDecoder(type_name).layout
    names = [f.name for f in fields]
    rates = [f.name for f in fields if f.name.endswith("rate") and f.base == "float64"]
    seqs = [i for i, f in enumerate(fields) if f.kind == "sequence" and f.base in _PRIM_DTYPE]
    if "first_sample" not in names or not rates or not seqs:
        return None
    return seqs[0] + 1, rates[0]


# ---------------------------------------------------------------------------------------------
# Provenance


def git_revision(path: str | os.PathLike | None = None) -> str:
    """``git rev-parse HEAD`` of the bowsim source tree (``+dirty`` if modified), or "unknown"."""
    where = Path(path) if path else Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=where, capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return rev + ("+dirty" if dirty.strip() else "")


def software_versions() -> dict[str, str]:
    """Versions of Python, bowsim and the packages a recording depends on."""
    out = {"python": platform.python_version(), "bowsim": bowsim_core.__version__}
    for dist in VERSIONED_DISTRIBUTIONS:
        try:
            out[dist] = _dist.version(dist)
        except _dist.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 hex digest of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def provenance_from_run_config(cfg: dict[str, Any]) -> dict[str, str]:
    """Return the ``bowsim`` record entries carried by a decoded ``bowsim_msgs/RunConfig``."""
    return {
        "run_id": cfg["run_id"],
        "software_version": cfg["software_version"],
        "git_revision": cfg["git_revision"],
        "parameters_yaml": cfg["parameters_yaml"],
        "data_files": json.dumps(list(cfg["data_files"])),
        "data_file_sha256": json.dumps(list(cfg["data_file_sha256"])),
        "gesture_source": cfg["gesture_source"],
        "body": cfg["body"],
        "sample_rate": repr(float(cfg["sample_rate"])),
        "output_sample_rate": repr(float(cfg["output_sample_rate"])),
        "initial_condition": cfg.get("initial_condition", ""),
    }


# ---------------------------------------------------------------------------------------------
# The rosbag2 metadata record (ros-integration.md §1.5)


@dataclass(frozen=True)
class BagTopic:
    """One topic of the ``rosbag2`` record: channel metadata as written, and its count."""

    name: str
    type_name: str
    offered_qos_profiles: str    # the channel's YAML string
    type_hash: str
    message_count: int


def rosbag2_record(file_name: str, topics: Sequence[BagTopic], start_ns: int, end_ns: int,
                   custom_data: dict[str, str]) -> dict[str, str]:
    """Build the ``rosbag2`` metadata record: ``serialized_metadata`` = bag metadata version 9.

    ``offered_qos_profiles`` is a YAML sequence inside it (v9), while the channel metadata
    keeps the string form; ``custom_data`` carries string values only.
    """
    count = sum(t.message_count for t in topics)
    duration = max(0, end_ns - start_ns)
    doc = {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": count,
        "topics_with_message_count": [{
            "topic_metadata": {
                "name": t.name, "type": t.type_name, "serialization_format": MESSAGE_ENCODING,
                "offered_qos_profiles": yaml.safe_load(t.offered_qos_profiles) or [],
                "type_description_hash": t.type_hash},
            "message_count": t.message_count} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start_ns},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": {str(k): str(v) for k, v in custom_data.items()},
        "ros_distro": "jazzy",
    }
    return {"serialized_metadata": yaml.safe_dump(doc, sort_keys=False)}


# ---------------------------------------------------------------------------------------------
# Writer


@dataclass
class TopicStats:
    """What the writer saw on one topic."""

    type_name: str
    messages: int = 0
    last_log_time: int = -1
    log_time_adjusted: int = 0   # receive times moved forward: the clock went backwards
    next_sample: int | None = None
    gaps: int = 0                # discontinuities in first_sample (lost blocks), a missing
    missing_samples: int = 0     # start (first block after sample 0) and a missing end
    dropped_blocks: int = 0      # missing_samples / block length at each gap
    resets: int = 0              # first_sample went backwards (simulator reset)
    block_length: int = 0        # samples in the last block

    def count_gap(self, missing: int, block_length: int) -> None:
        """Count ``missing`` samples lost in one gap of blocks of ``block_length``."""
        self.gaps += 1
        self.missing_samples += missing
        self.dropped_blocks += -(-missing // max(block_length, 1))

    def count_missing_end(self, end_sample: int, block_length: int) -> None:
        """Count the samples missing at the end of the source's current run as a gap.

        The source published up to ``end_sample`` (exclusive) in its current run: what never arrived
        after the last recorded block (the whole run if none did) counts as a gap.
        """
        last = self.next_sample or 0
        if end_sample > last:
            self.count_gap(end_sample - last, self.block_length or block_length)


class McapRunWriter:
    """Write one run as a flat rosbag2-compatible ``.mcap`` from raw CDR bytes.

    ``log_time`` = the receive time given to :meth:`write` (default the wall clock), made
    strictly increasing in file order (+1 ns where the clock stood still; a clock that went
    backwards is counted in ``log_time_adjusted``); ``publish_time`` = the message's header
    stamp, or ``log_time`` for types without one (§1.1, §1.6). At open the writer writes the
    ``rosbag2`` record and the ``bowsim`` provenance record and flushes them to the file;
    :meth:`update_provenance` writes the grown provenance at once. :meth:`finish` adds the
    end-of-run counters (``bowsim_run_end``), the final ``rosbag2`` record, the summary,
    statistics and indexes; it is idempotent and also runs on ``with`` exit.

    :param output: path or binary file object (e.g. ``io.BytesIO``).
    :param chunk_size: uncompressed chunk size [bytes].
    :param compression: ``"zstd"``, ``"lz4"`` or ``"none"``.
    :param provenance: entries for the ``bowsim`` record written at open.
    """

    def __init__(self, output: str | os.PathLike | IO[bytes], *, chunk_size: int = 1 << 20,
                 compression: str = "zstd", provenance: dict[str, str] | None = None):
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f"compression = {compression!r} is not one of {sorted(comp)}")
        if isinstance(output, (str, os.PathLike)):
            self._file: IO[bytes] | None = open(output, "wb")  # noqa: SIM115 (closed in finish)
            stream: IO[bytes] = self._file
            self.file_name = Path(output).name
        else:
            self._file, stream = None, output
            self.file_name = ""
        self._writer = Writer(stream, chunk_size=chunk_size, compression=comp[compression])
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._channel_meta: dict[str, dict[str, str]] = {}
        self._stamped: dict[str, bool] = {}
        self._block: dict[str, tuple[CdrDecoder, int, str] | None] = {}
        self.topics: dict[str, TopicStats] = {}
        self.provenance: dict[str, str] = {
            "software_version": bowsim_core.__version__,
            "software_versions": json.dumps(software_versions(), sort_keys=True),
            "git_revision": git_revision(),
            "recorder": LIBRARY,
            "wall_clock_start_ns": str(time.time_ns()),
            "sim_time_epoch": "0 (sim time in ns since the start of the simulation)",
            "log_time": "receive time on the recorder's clock; publish_time: the message stamp",
        }
        self.provenance.update({str(k): str(v) for k, v in (provenance or {}).items()})
        self._first_log_time: int | None = None
        self._last_receive_time = self._last_log_time = -1
        self._finished = False
        self._write_start_records()

    def _write_start_records(self) -> None:
        """``rosbag2`` (no messages yet) and ``bowsim`` records, flushed to the file at once."""
        start = int(self.provenance["wall_clock_start_ns"])
        self._writer.add_metadata(ROSBAG2_RECORD, rosbag2_record(
            self.file_name, [], start, start, self.provenance))
        self._write_provenance()

    def _write_provenance(self) -> None:
        self._writer.add_metadata(PROVENANCE_RECORD, dict(self.provenance))
        self._writer.flush()

    def add_topic(self, topic: str, type_name: str,
                  offered_qos: Sequence[OfferedQos] = (), type_hash: str | None = None) -> int:
        """Register a channel (and its schema once per type); returns the channel id.

        :param topic: fully qualified topic name (leading ``/``).
        :param type_name: ``pkg/msg/Type``.
        :param offered_qos: QoS of the publishers seen in discovery.
        :param type_hash: ``RIHS01_...``; read from the share directory if not given.
        """
        if not topic.startswith("/"):
            raise ValueError(f"topic = {topic!r} must be fully qualified (start with '/')")
        if topic in self._channels:
            raise ValueError(f"topic {topic} is already registered")
        type_name = full_type_name(type_name)
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING,
                data=message_definition(type_name).encode("utf-8"))
        meta = {"offered_qos_profiles": offered_qos_yaml(offered_qos),
                "topic_type_hash": type_hash or topic_type_hash(type_name)}
        cid = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=self._schemas[type_name],
            metadata=meta)
        self._channels[topic] = cid
        self._channel_meta[topic] = meta
        self._stamped[topic] = _stamp_first(type_name)
        blk = _block_fields(type_name)
        self._block[topic] = (CdrDecoder(type_name), *blk) if blk else None
        self.topics[topic] = TopicStats(type_name)
        return cid

    def write(self, topic: str, data: bytes, receive_time: int | None = None) -> int:
        """Append one raw CDR message; returns the ``log_time`` used [ns].

        :param receive_time: when the recorder received it, on its clock [ns]; default the
            wall clock (``time.time_ns()``).
        """
        if self._finished:
            raise ValueError("write() after finish()")
        st = self.topics[topic]
        log_time = self._log_time(st, time.time_ns() if receive_time is None else receive_time)
        blk = self._block[topic]
        if blk is not None:
            self._check_continuity(st, blk, data)
        self._writer.add_message(
            channel_id=self._channels[topic], log_time=log_time, data=data,
            publish_time=stamp_ns(data) if self._stamped[topic] else log_time, sequence=0)
        st.messages += 1
        st.last_log_time = log_time
        return log_time

    def _log_time(self, st: TopicStats, receive_time: int) -> int:
        """Return the receive time, made strictly increasing in file order.

        The order is what mcap doctor --strict-message-order checks; players reorder equal times
        (rosbag2 #2173).
        """
        if self._first_log_time is None:
            self._first_log_time = receive_time
        elif receive_time < self._last_receive_time:
            st.log_time_adjusted += 1
        self._last_receive_time = receive_time
        self._last_log_time = max(receive_time, self._last_log_time + 1)
        return self._last_log_time

    @staticmethod
    def _check_continuity(st: TopicStats, blk: tuple[CdrDecoder, int, str], data: bytes) -> None:
        dec, n_fields, _ = blk
        head = dec.decode(data, max_fields=n_fields)
        first = int(head["first_sample"])
        n = len(head[dec.fields[n_fields - 1]])
        expected = 0 if st.next_sample is None else st.next_sample  # a run starts at sample 0
        if first < expected:
            st.resets += 1
        elif first > expected:
            st.count_gap(first - expected, n)
        st.next_sample = first + n
        st.block_length = n

    def update_provenance(self, entries: dict[str, str]) -> None:
        """Add entries to the provenance and, if that changes it, rewrite the ``bowsim`` record.

        The record is written again at once (readers take the last one).
        """
        new = {str(k): str(v) for k, v in entries.items()}
        if self._finished or all(self.provenance.get(k) == v for k, v in new.items()):
            return
        self.provenance.update(new)
        self._write_provenance()

    def flush(self) -> None:
        """End the open chunk and flush the file.

        A crash (``kill -9``) then loses nothing written so far.
        """
        if not self._finished:
            self._writer.flush()

    @property
    def dropped_blocks(self) -> int:
        """Blocks missing from the block topics (first_sample discontinuities)."""
        return sum(st.dropped_blocks for st in self.topics.values())

    def _run_end_record(self) -> dict[str, str]:
        """Return the ``bowsim_run_end`` record: what the writer counted over the run."""
        return {
            "wall_clock_end_ns": str(time.time_ns()),
            "messages": str(sum(s.messages for s in self.topics.values())),
            "dropped_blocks": str(self.dropped_blocks),
            "topics": json.dumps({
                t: {"type": s.type_name, "messages": s.messages, "gaps": s.gaps,
                    "missing_samples": s.missing_samples, "resets": s.resets,
                    "log_time_adjusted": s.log_time_adjusted} for t, s in self.topics.items()}),
        }

    def _bag_topics(self) -> list[BagTopic]:
        return [BagTopic(t, s.type_name, self._channel_meta[t]["offered_qos_profiles"],
                         self._channel_meta[t]["topic_type_hash"], s.messages)
                for t, s in self.topics.items()]

    def finish(self) -> None:
        """Write the run-end counters, the final ``rosbag2`` record, summary, statistics and footer.

        Close a file opened here.
        """
        if self._finished:
            return
        self._finished = True
        self._writer.add_metadata(RUN_END_RECORD, self._run_end_record())
        first = (int(self.provenance["wall_clock_start_ns"]) if self._first_log_time is None
                 else self._first_log_time)
        self._writer.add_metadata(ROSBAG2_RECORD, rosbag2_record(
            self.file_name, self._bag_topics(), first, max(self._last_log_time, first),
            self.provenance))
        self._writer.finish()
        if self._file is not None:
            self._file.close()

    def __enter__(self) -> McapRunWriter:
        """Return the writer itself for the ``with`` block."""
        return self

    def __exit__(self, *exc) -> None:
        """Call :meth:`finish` on leaving the ``with`` block."""
        self.finish()


# ---------------------------------------------------------------------------------------------
# Reader


@dataclass(frozen=True)
class Gap:
    """Missing samples in a block topic: ``n_missing`` samples from ``start_sample`` on."""

    start_sample: int
    n_missing: int


@dataclass
class BlockSeries:
    """One block topic of a run, concatenated on its sample grid.

    ``signals[name][i]`` is sample ``first_sample + i``; samples lost in gaps are NaN in float
    arrays and 0 in integer arrays, with ``valid`` False there. ``block_values`` holds the
    per-block scalars other than the time base (e.g. ``probe_position``), one per block.
    """

    topic: str
    type_name: str
    sample_rate: float
    first_sample: int
    signals: dict[str, np.ndarray]
    valid: np.ndarray
    gaps: list[Gap]
    block_first_samples: np.ndarray
    block_values: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Length of every signal array [samples]."""
        return int(self.valid.size)

    @property
    def sample_index(self) -> np.ndarray:
        """Sample index of every array element (int64)."""
        return self.first_sample + np.arange(self.n_samples, dtype=np.int64)

    @property
    def time(self) -> np.ndarray:
        """Sim time of every sample [s] (display only; the sample index is exact)."""
        return self.sample_index / self.sample_rate


def _incomplete(path: Any, exc: Exception) -> DataFileError:
    return DataFileError(
        path, None, f"not a complete MCAP file ({type(exc).__name__}: {exc}); it is truncated, "
        f"corrupt or was not finalised (recorder killed). "
        f"Recover the complete chunks with: bowsim recover {path} -o FIXED.mcap"
    )


class RunReader:
    """Read a bowsim ``.mcap`` run (needs the summary; see :func:`recover` otherwise).

    :param source: path or binary file object positioned anywhere (it is seeked).
    """

    def __init__(self, source: str | os.PathLike | IO[bytes]):
        self.path = source if isinstance(source, (str, os.PathLike)) else "<stream>"
        self._file = open(source, "rb") if isinstance(source, (str, os.PathLike)) else source  # noqa: SIM115
        try:
            self._reader = make_reader(self._file)
            self.header = self._reader.get_header()
            self.summary = self._reader.get_summary()
        except (McapError, struct.error, EOFError, ValueError, OSError) as exc:
            self.close()
            raise _incomplete(self.path, exc) from exc
        if self.summary is None or self.summary.statistics is None:
            self.close()
            raise _incomplete(self.path, ValueError("no summary/statistics section"))
        self._channel_by_topic = {c.topic: c for c in self.summary.channels.values()}

    def close(self) -> None:
        """Close a file opened by the reader."""
        if isinstance(self.path, (str, os.PathLike)) and not self._file.closed:
            self._file.close()

    def __enter__(self) -> RunReader:
        """Return the reader itself for the ``with`` block."""
        return self

    def __exit__(self, *exc) -> None:
        """Call :meth:`close` on leaving the ``with`` block."""
        self.close()

    @property
    def topics(self) -> dict[str, str]:
        """Topic -> type name (``pkg/msg/Type``) of every channel."""
        return {c.topic: self.summary.schemas[c.schema_id].name
                for c in self.summary.channels.values()}

    def channel(self, topic: str) -> Channel:
        """Return the MCAP channel record of ``topic``."""
        if topic not in self._channel_by_topic:
            raise DataFileError(self.path, None,
                                f"no topic {topic!r}; topics: {sorted(self.topics)}")
        return self._channel_by_topic[topic]

    def definition(self, topic: str) -> str:
        """Return the ``ros2msg`` definition ``topic`` was recorded with (its schema's data)."""
        try:
            return self.summary.schemas[self.channel(topic).schema_id].data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DataFileError(self.path, None, f"schema of {topic} is not UTF-8 text "
                                f"({exc})") from None

    def decoder(self, topic: str) -> CdrDecoder:
        """Return a decoder for ``topic`` by the file's own schema.

        The file's schema may differ from the installed definition of its type.
        """
        return CdrDecoder(self.topics[topic], self.definition(topic))

    def message_count(self, topic: str) -> int:
        """Messages on ``topic`` according to the Statistics record."""
        return int(self.summary.statistics.channel_message_counts.get(self.channel(topic).id, 0))

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (the last one of each name wins, as rosbag2 reads)."""
        return {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}

    def iter_raw(self, topics: Iterable[str] | None = None
                 ) -> Iterator[tuple[str, Message]]:
        """``(topic, message)`` in log-time order; ``message.data`` is the CDR bytes."""
        names = None if topics is None else list(topics)
        for name in names or ():
            self.channel(name)
        try:
            for _, channel, message in self._reader.iter_messages(topics=names,
                                                                  log_time_order=True):
                yield channel.topic, message
        except (McapError, struct.error, EOFError, ValueError) as exc:
            raise _incomplete(self.path, exc) from exc

    def messages(self, topic: str) -> list[dict[str, Any]]:
        """Return the decoded messages of ``topic`` (arrays as numpy views).

        ``_log_time`` and ``_publish_time`` [ns] are added to each.
        """
        dec = self.decoder(topic)
        out = []
        for _, m in self.iter_raw([topic]):
            d = dec.decode(m.data)
            d["_log_time"], d["_publish_time"] = m.log_time, m.publish_time
            out.append(d)
        return out

    def table(self, topic: str) -> dict[str, np.ndarray]:
        """Return the scalar fields of every message of ``topic`` as columns.

        ``header`` is flattened to ``stamp_ns`` and ``frame_id``; ``log_time`` and ``publish_time``
        [ns] are added as columns.
        """
        return _table(self.messages(topic))

    def segments(self, topic: str) -> list[BlockSeries]:
        """Return a block topic as contiguous series.

        A new segment starts where ``first_sample`` goes backwards (simulator reset, replay loop).
        """
        type_name = self.topics[self.channel(topic).topic]
        dec = self.decoder(topic)
        return _segments(topic, type_name, (dec.decode(m.data) for _, m in self.iter_raw([topic])))

    def signals(self, topic: str) -> BlockSeries:
        """Return the one segment of a block topic (:meth:`segments` if the run was reset)."""
        return _one_segment(self.path, topic, self.segments(topic))


class MessageLog:
    """Decoded messages as they arrive (the live Rerun bridge), read like a :class:`RunReader`.

    It offers ``topics``, ``message_count``, ``table``, ``segments`` and ``signals``.

    :param types: topic -> type name of the topics kept.
    :param fields: per topic, the array fields kept (copied out of the message); the scalars
        are always kept. Default: every field.
    """

    path = "<live>"

    def __init__(self, types: dict[str, str], fields: dict[str, Iterable[str]] | None = None):
        self.topics = dict(types)
        self._fields = {t: frozenset(f) for t, f in (fields or {}).items()}
        self._messages: dict[str, list[dict[str, Any]]] = {t: [] for t in types}

    def add(self, topic: str, msg: dict[str, Any]) -> None:
        """Keep ``msg`` (decoded by :class:`CdrDecoder`) of ``topic``; other topics are ignored."""
        if topic not in self._messages:
            return
        keep = self._fields.get(topic)
        if keep is not None:
            msg = {k: (np.array(v) if k in keep else None) if isinstance(v, np.ndarray) else v
                   for k, v in msg.items()}
            msg = {k: v for k, v in msg.items() if v is not None}
        self._messages[topic].append(msg)

    def message_count(self, topic: str) -> int:
        """Messages kept of ``topic``."""
        return len(self._messages.get(topic, ()))

    def table(self, topic: str) -> dict[str, np.ndarray]:
        """Scalar fields as columns, as :meth:`RunReader.table` (without the log times)."""
        return _table(self._messages[topic])

    def segments(self, topic: str) -> list[BlockSeries]:
        """Return a block topic as contiguous series, as :meth:`RunReader.segments`."""
        return _segments(topic, self.topics[topic], self._messages[topic])

    def signals(self, topic: str) -> BlockSeries:
        """Return the one segment of a block topic."""
        return _one_segment(self.path, topic, self.segments(topic))


def _table(rows: Iterable[dict[str, Any]]) -> dict[str, np.ndarray]:
    cols: dict[str, list] = {}
    for r in rows:
        for k, v in r.items():
            if k == "header":
                cols.setdefault("stamp_ns", []).append(
                    v["stamp"]["sec"] * 1_000_000_000 + v["stamp"]["nanosec"])
                cols.setdefault("frame_id", []).append(v["frame_id"])
            elif isinstance(v, (int, float, str, bool, np.generic)):
                cols.setdefault(k.lstrip("_"), []).append(v)
    return {k: np.asarray(v) for k, v in cols.items()}


def _segments(topic: str, type_name: str, decoded: Iterable[dict[str, Any]]
              ) -> list[BlockSeries]:
    blk = _block_fields(type_name)
    if blk is None:
        raise DataFileError(topic, None, f"type {type_name} is not a block topic "
                            "(first_sample, a sample rate and array fields)")
    _, rate_field = blk
    groups: list[list[dict[str, Any]]] = []
    nxt = None
    for d in decoded:
        first = int(d["first_sample"])
        if nxt is None or first < nxt:
            groups.append([])
        groups[-1].append(d)
        arrays = [v for v in d.values() if isinstance(v, np.ndarray)]
        nxt = first + (len(arrays[0]) if arrays else 0)
    return [_concat(topic, type_name, rate_field, g) for g in groups]


def _one_segment(path: Any, topic: str, segs: list[BlockSeries]) -> BlockSeries:
    if len(segs) != 1:
        raise DataFileError(path, None, f"{topic} has {len(segs)} segments "
                            "(simulator resets); use RunReader.segments()")
    return segs[0]


def _concat(topic: str, type_name: str, rate_field: str, blocks: list[dict]) -> BlockSeries:
    firsts = np.array([int(b["first_sample"]) for b in blocks], dtype=np.int64)
    arrays = [k for k, v in blocks[0].items() if isinstance(v, np.ndarray)]
    lens = np.array([len(b[arrays[0]]) for b in blocks], dtype=np.int64)
    for b, n in zip(blocks, lens, strict=True):
        bad = [k for k in arrays if len(b[k]) != n]
        if bad:
            raise DataFileError(topic, None, f"block at sample {b['first_sample']} has arrays of "
                                f"unequal length ({', '.join(bad)} != {n})")
    first = int(firsts[0])
    total = int(firsts[-1] + lens[-1] - first)
    valid = np.zeros(total, dtype=bool)
    offs = firsts - first
    for o, n in zip(offs, lens, strict=True):
        valid[o:o + n] = True
    gaps = [Gap(int(firsts[i - 1] + lens[i - 1]), int(firsts[i] - firsts[i - 1] - lens[i - 1]))
            for i in range(1, len(blocks)) if firsts[i] != firsts[i - 1] + lens[i - 1]]
    signals = {}
    for k in arrays:
        dt = blocks[0][k].dtype
        if gaps:
            out = np.full(total, np.nan if dt.kind == "f" else 0, dtype=dt)
            for b, o, n in zip(blocks, offs, lens, strict=True):
                out[o:o + n] = b[k]
        else:
            out = np.concatenate([b[k] for b in blocks]).astype(dt.newbyteorder("="), copy=False)
        signals[k] = np.ascontiguousarray(out)
    scalars = [k for k, v in blocks[0].items()
               if k not in ("first_sample", rate_field, "header") and not isinstance(v, np.ndarray)
               and isinstance(v, (int, float))]
    return BlockSeries(
        topic=topic, type_name=type_name, sample_rate=float(blocks[0][rate_field]),
        first_sample=first, signals=signals, valid=valid, gaps=gaps, block_first_samples=firsts,
        block_values={k: np.array([b[k] for b in blocks]) for k in scalars})


# ---------------------------------------------------------------------------------------------
# Recovery


@dataclass
class RecoveryReport:
    """What :func:`recover` kept and lost."""

    messages: int = 0
    chunks: int = 0
    bad_chunks: int = 0
    orphan_messages: int = 0    # messages whose channel definition was lost
    truncated_at: int | None = None   # byte offset where reading stopped, None if complete
    error: str = ""

    def summary(self) -> str:
        """One-paragraph human-readable account."""
        end = ("the file was complete" if self.truncated_at is None
               else f"reading stopped at byte {self.truncated_at}: {self.error}")
        return (f"kept {self.messages} messages from {self.chunks} complete chunks; "
                f"{self.bad_chunks} corrupt chunks and {self.orphan_messages} messages without "
                f"a channel dropped; {end}")


def recover(source: str | os.PathLike | IO[bytes], output: str | os.PathLike | IO[bytes]
            ) -> RecoveryReport:
    """Copy every complete, CRC-valid chunk of a damaged run into a new, finalised file.

    Schemas, channels (with their metadata) and metadata records (the provenance written at
    open among them) are carried over, the ``rosbag2`` record is rebuilt for what was kept,
    and a ``bowsim_recovery`` record says what was lost. A file whose metadata survived but
    no chunk is recovered with 0 messages. A path ``output`` appears only once complete.
    Raises :class:`DataFileError` if the source is not an MCAP file or holds neither a
    complete chunk nor metadata.
    """
    src = open(source, "rb") if isinstance(source, (str, os.PathLike)) else source  # noqa: SIM115
    rep = RecoveryReport()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: list[Metadata] = []
    kept: list[Message] = []
    head = src.read(8)
    src.seek(-len(head), os.SEEK_CUR)
    if head != b"\x89MCAP0\r\n":
        raise DataFileError(source, None, f"not an MCAP file (magic {head!r})")
    reader = StreamReader(src, emit_chunks=True, record_size_limit=1 << 30)
    try:
        for rec in reader.records:
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception:  # noqa: BLE001 (any decompression/CRC failure: drop the chunk)
                    rep.bad_chunks += 1
                    continue
                rep.chunks += 1
                for r in inner:
                    _collect(r, schemas, channels, kept)
            elif isinstance(rec, Metadata):
                metadata.append(rec)
            else:
                _collect(rec, schemas, channels, kept)
    except Exception as exc:  # noqa: BLE001 (truncation shows up as any parse error)
        rep.truncated_at = src.tell()
        rep.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    finally:
        if isinstance(source, (str, os.PathLike)):
            src.close()
    if not kept and not metadata:
        raise DataFileError(source, None, f"no complete chunk with messages and no metadata "
                            f"could be recovered ({rep.summary()})")
    if isinstance(output, (str, os.PathLike)):
        with atomic_output(output) as tmp, open(tmp, "wb") as dst:
            _write_recovered(dst, Path(output).name, str(source), schemas, channels, metadata,
                             kept, rep)
    else:
        _write_recovered(output, "", str(source), schemas, channels, metadata, kept, rep)
    return rep


def _write_recovered(dst: IO[bytes], file_name: str, source: str, schemas: dict[int, Schema],
                     channels: dict[int, Channel], metadata: list[Metadata],
                     kept: list[Message], rep: RecoveryReport) -> None:
    w = Writer(dst, compression=CompressionType.ZSTD)
    w.start(profile=PROFILE, library=LIBRARY)
    sid = {k: w.register_schema(s.name, s.encoding, s.data) for k, s in schemas.items()}
    cid = {}
    for k, c in channels.items():
        if c.schema_id in sid:
            cid[k] = w.register_channel(c.topic, c.message_encoding, sid[c.schema_id],
                                        dict(c.metadata))
    kept.sort(key=lambda m: m.log_time)  # stable: file order where log times are equal
    orphans = [m for m in kept if m.channel_id not in cid]
    kept = [m for m in kept if m.channel_id in cid]
    rep.orphan_messages, rep.messages = len(orphans), len(kept)
    # the layout of a recorder's file: rosbag2 and provenance first, counters and rosbag2 last
    provenance: dict[str, str] = {}
    for md in metadata:
        if md.name == PROVENANCE_RECORD:
            provenance = dict(md.metadata)
    start = kept[0].log_time if kept else int(provenance.get("wall_clock_start_ns", 0))
    topics = [BagTopic(channels[k].topic, schemas[channels[k].schema_id].name,
                       channels[k].metadata.get("offered_qos_profiles", "[]"),
                       channels[k].metadata.get("topic_type_hash", ""),
                       sum(1 for m in kept if m.channel_id == k)) for k in cid]
    bag = rosbag2_record(file_name, topics, start, kept[-1].log_time if kept else start,
                         provenance)
    w.add_metadata(ROSBAG2_RECORD, bag)
    for md in metadata:
        if md.name != ROSBAG2_RECORD:  # rebuilt for what was kept
            w.add_metadata(md.name, dict(md.metadata))
    for m in kept:
        w.add_message(cid[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
    w.add_metadata("bowsim_recovery", {
        "source": source, "summary": rep.summary(),
        "messages": str(rep.messages), "chunks": str(rep.chunks),
        "bad_chunks": str(rep.bad_chunks)})
    w.add_metadata(ROSBAG2_RECORD, bag)
    w.finish()


def _collect(rec, schemas, channels, kept) -> None:
    if isinstance(rec, Schema):
        schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        channels[rec.id] = rec
    elif isinstance(rec, Message):
        kept.append(rec)


# ---------------------------------------------------------------------------------------------
# CLI: bowsim recover


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bowsim recover``."""
    parser.add_argument("run", type=InputPath, help="damaged .mcap (e.g. the recorder was killed)")
    parser.add_argument("-o", "--output", type=OutputPath, required=True,
                        help="recovered .mcap to write")


def run(args: argparse.Namespace) -> int:
    """``bowsim recover RUN.mcap -o FIXED.mcap``."""
    rep = recover(args.run, args.output)
    print(f"{args.output}: {rep.summary()}")
    return 0
