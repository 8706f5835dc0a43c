"""Parse the bowsim_msgs .msg files (fields and constants), for the contract tests."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

MSG_DIR = Path(__file__).resolve().parents[1] / "ros_ws" / "src" / "bowsim_msgs" / "msg"


@dataclass(frozen=True)
class MsgDef:
    """Fields ``{name: type}`` and constants ``{name: (type, value)}`` of one .msg file."""

    name: str
    fields: dict[str, str]
    constants: dict[str, tuple[str, str]]


def parse_msg(path: Path) -> MsgDef:
    """Parse one ``.msg`` file (ROS 2 interface definition syntax)."""
    fields: dict[str, str] = {}
    constants: dict[str, tuple[str, str]] = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"(\S+)\s+([A-Z][A-Z0-9_]*)\s*=\s*(\S+)", line)
        if m:
            constants[m.group(2)] = (m.group(1), m.group(3))
            continue
        typ, name = line.split()[:2]
        fields[name] = typ
    return MsgDef(path.stem, fields, constants)


def all_msgs() -> list[MsgDef]:
    """Every message definition of bowsim_msgs, sorted by name."""
    return [parse_msg(p) for p in sorted(MSG_DIR.glob("*.msg"))]
