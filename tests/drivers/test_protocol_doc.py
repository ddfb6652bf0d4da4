"""docs/protocol.md's frame table is the DBC's: regenerated here and compared line by line."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import cantools

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
PER_NODE = {
    "EMCY": 0x080,
    "FEEDBACK": 0x180,
    "COMMAND": 0x200,
    "STATUS": 0x280,
    "SESSION": 0x300,
    "POSITION": 0x380,
    "HEARTBEAT": 0x700,
}


def _signal(s: cantools.database.can.Signal) -> str:
    text = f"`{s.name}` {s.start}\\|{s.length}{'s' if s.is_signed else ''}"
    if s.scale != 1:
        text += f" ×{s.scale:g}"
    if s.offset:
        text += f" offset {s.offset:g}"
    return text + (f" {s.unit}" if s.unit else "")


def frame_table() -> list[str]:
    """The markdown frame table rendered from ``protocol.dbc`` (node 1 stands for node n)."""
    db = cantools.database.load_file(str(resources.files("hilctl_drivers") / "protocol.dbc"))
    rows = [
        "| id | frame | from | bytes | signals (start\\|length bits, s = signed, scale, unit) |",
        "|---|---|---|---|---|",
    ]
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        base, _, node = m.name.partition("_")
        if node and node != "1":
            continue
        fid = f"0x{PER_NODE[base]:03X}+n" if node else f"0x{m.frame_id:03X}"
        rows.append(
            f"| {fid} | {base} | {m.senders[0].lower()} | {m.length} | "
            + ", ".join(_signal(s) for s in m.signals)
            + " |"
        )
    return rows


def test_doc_table_matches_dbc() -> None:
    lines = DOC.read_text().splitlines()
    table = frame_table()
    start = lines.index(table[0])
    assert lines[start : start + len(table)] == table
