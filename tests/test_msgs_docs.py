"""msgs_docs/ documents every field and constant of every bowsim_msgs message, and no more."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from msgdefs import MSG_DIR, all_msgs, parse_msg

DOCS = Path(__file__).resolve().parents[1] / "msgs_docs"
ROW = re.compile(r"^\|\s*`([^`]+)`\s*\|\s*`([^`]+)`\s*\|(.*)\|\s*$")


def doc_tables(page: Path) -> dict[str, dict[str, list[str]]]:
    """Rows of the tables under each '## <section>' heading: {section: {name: [type, cells...]}}."""
    tables: dict[str, dict[str, list[str]]] = {}
    section = None
    for line in page.read_text().splitlines():
        if line.startswith("## "):
            section = line[3:].strip().lower()
            tables[section] = {}
            continue
        m = ROW.match(line)
        if m and section is not None:
            name = m.group(1)
            if name in tables[section]:
                raise AssertionError(f"{page.name}: `{name}` documented twice in '{section}'")
            cells = [c.strip() for c in m.group(3).split("|")]
            tables[section][name] = [m.group(2), *cells]
    return tables


def check_page(msg, page: Path) -> list[str]:
    """Every discrepancy between one .msg definition and its docs page, as sentences."""
    problems = []
    tables = doc_tables(page)
    documented = tables.get("fields", {})
    for name, typ in msg.fields.items():
        if name not in documented:
            problems.append(f"field `{name}` of {msg.name}.msg is not documented in {page}")
            continue
        doc_type, unit, meaning = documented[name][0], documented[name][1], documented[name][2]
        if doc_type != typ:
            problems.append(f"field `{name}`: type `{typ}` in the .msg, `{doc_type}` in the docs")
        if not unit or not meaning:
            problems.append(f"field `{name}`: unit and meaning must both be given")
    for name in documented.keys() - msg.fields.keys():
        problems.append(f"`{name}` is documented in {page} but is not a field of {msg.name}.msg")
    consts = tables.get("constants", {})
    for name, (typ, value) in msg.constants.items():
        if name not in consts:
            problems.append(f"constant `{name}` of {msg.name}.msg is not documented in {page}")
            continue
        doc_type, doc_value, meaning = consts[name][0], consts[name][1], consts[name][2]
        if (doc_type, doc_value) != (typ, value):
            problems.append(f"constant `{name}`: {typ} = {value} in the .msg, "
                            f"{doc_type} = {doc_value} in the docs")
        if not meaning:
            problems.append(f"constant `{name}`: meaning missing")
    for name in consts.keys() - msg.constants.keys():
        problems.append(f"`{name}` is documented in {page} but is not a constant of {msg.name}.msg")
    return problems


@pytest.mark.parametrize("msg", all_msgs(), ids=lambda m: m.name)
def test_every_field_and_constant_documented(msg):
    page = DOCS / "messages" / f"{msg.name}.md"
    assert page.exists(), f"msgs_docs/messages/{msg.name}.md is missing"
    assert check_page(msg, page) == []


def test_no_page_without_message():
    pages = {p.stem for p in (DOCS / "messages").glob("*.md")}
    assert pages == {m.name for m in all_msgs()}


def test_check_detects_undocumented_field(tmp_path):
    """The check itself fails when a field is added to a .msg without docs."""
    src = MSG_DIR / "BridgeBlock.msg"
    changed = tmp_path / "BridgeBlock.msg"
    changed.write_text(src.read_text() + "\n# new\nfloat64[] torque_z\n")
    problems = check_page(parse_msg(changed), DOCS / "messages" / "BridgeBlock.md")
    assert problems == [
        "field `torque_z` of BridgeBlock.msg is not documented in "
        f"{DOCS / 'messages' / 'BridgeBlock.md'}"
    ]


def test_topic_pages_match_overview():
    """Each topic page names its type, QoS, rate, publisher and subscribers; the overview agrees."""
    overview = dict(
        (m.group(1), (m.group(2), m.group(3)))
        for m in re.finditer(r"^\| \[`([^`]+)`\]\(topics/([^)]+)\) \| `([^`]+)` \|",
                             (DOCS / "README.md").read_text(), re.M)
    )
    msgs = {m.name for m in all_msgs()}
    pages = sorted((DOCS / "topics").glob("*.md"))
    assert len(pages) == len(overview)
    for page in pages:
        text = page.read_text()
        topic = re.search(r"^# `([^`]+)`", text, re.M).group(1)
        typ = re.search(r"^\| type \| `([^`]+)` \|", text, re.M).group(1)
        for prop in ("QoS", "rate", "publisher", "subscribers"):
            assert re.search(rf"^\| {prop} \| .+\|$", text, re.M), f"{page.name}: no {prop}"
        assert overview[topic] == (page.name, typ), topic
        if typ.startswith("bowsim_msgs/"):
            assert typ.split("/")[-1] in msgs, f"{topic}: unknown message {typ}"


def test_topic_pages_match_the_nodes_qos_table():
    """Type and QoS on every topic page equal what the nodes use (bowsim_nodes.qos.TOPICS)."""
    pytest.importorskip("rclpy")
    from bowsim_nodes.qos import TOPICS

    pages = {}
    for page in (DOCS / "topics").glob("*.md"):
        text = page.read_text()
        topic = re.search(r"^# `([^`]+)`", text, re.M).group(1)
        typ = re.search(r"^\| type \| `([^`]+)` \|", text, re.M).group(1)
        qos = re.search(r"^\| QoS \| (KEEP_LAST) (\d+), (RELIABLE|BEST_EFFORT), "
                        r"(VOLATILE|TRANSIENT_LOCAL)", text, re.M)
        assert qos, f"{page.name}: QoS must read 'KEEP_LAST <depth>, <reliability>, <durability>'"
        pages[topic] = (typ, qos.group(1), int(qos.group(2)), qos.group(3), qos.group(4))
    used = {topic: (typ, p.history.name, p.depth, p.reliability.name, p.durability.name)
            for topic, (typ, p) in TOPICS.items()}
    assert pages == used
