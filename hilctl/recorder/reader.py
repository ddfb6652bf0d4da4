"""Read a run back: indexed MCAP reader first, forward stream recovery when the file was cut short.

Cycle records are decoded in bulk: chunks are decompressed, their message records walked once to
find the ``/hil/cycle`` payload offsets, and all payloads are gathered into one buffer that a
single ``np.frombuffer`` with the record's offset dtype turns into a structured array.
"""

from __future__ import annotations

import io
import json
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, get_chunk_data_stream

from hilctl.exceptions import RecorderError
from hilctl.recorder.record import WireLayout, can_layout, cycle_layout
from hilctl.recorder.writer import CAN_TOPIC, CYCLE_TOPIC, EVENTS_TOPIC

#: what a damaged or cut-off file raises inside the mcap library and the decompressor
_DAMAGE = (McapError, struct.error, ValueError, EOFError, zstandard.ZstdError, CRCValidationError)
_SEGMENT_RE = re.compile(r"^(?P<stem>.+)-(?P<index>\d{3})\.mcap$")
_Q_RE = re.compile(r"^float64\[(\d+)\] q$", re.MULTILINE)


@dataclass
class RunLog:
    """Everything one run's log holds, decoded."""

    paths: list[Path]
    cycles: np.ndarray  # structured, cycle_dtype(n), in file order
    events: list[dict[str, Any]]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    can_frames: np.ndarray | None = None  # structured, can_dtype(), when /hil/can was recorded
    recovered: bool = False  # True when a file had to be read without its index (cut short)
    truncated_reason: str | None = None

    @property
    def path(self) -> Path:
        return self.paths[0]

    @property
    def n_joints(self) -> int:
        return int(self.cycles.dtype["q"].shape[0])


@dataclass
class _FileContent:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    # per chunk: decompressed bytes and (channel id, payload offset, payload length) per message
    chunks: list[tuple[bytes, np.ndarray]] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    recovered: bool = False
    reason: str | None = None


def resolve_segments(path: Path) -> list[Path]:
    """The files of one run: ``x-002.mcap`` -> every ``x-NNN.mcap``; ``x.mcap`` -> itself or its segments."""
    path = Path(path)
    m = _SEGMENT_RE.match(path.name)
    stem = m.group("stem") if m else path.name.removesuffix(".mcap")
    segments = sorted(p for p in path.parent.glob(f"{stem}-[0-9][0-9][0-9].mcap") if _SEGMENT_RE.match(p.name))
    if m or (not path.exists() and segments):
        return segments
    if not path.exists():
        raise RecorderError(f"log not found: {path}")
    return [path]


def _walk_chunk(chunk: Chunk, content: _FileContent) -> None:
    """Decompress one chunk (CRC checked), register its schemas/channels, index its messages."""
    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(size)
    rows: list[tuple[int, int, int]] = []
    pos, end = 0, len(data)
    unpack_q, unpack_h = struct.Struct("<Q").unpack_from, struct.Struct("<H").unpack_from
    while pos + 9 <= end:
        opcode = data[pos]
        (length,) = unpack_q(data, pos + 1)
        body = pos + 9
        if body + length > end:
            raise McapError(f"record overruns its chunk at offset {pos}")
        if opcode == Opcode.MESSAGE:
            rows.append((unpack_h(data, body)[0], body + 22, length - 22))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            rs = ReadDataStream(io.BytesIO(data[body : body + length]))
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(rs)
                content.schemas[schema.id] = schema
            else:
                channel = Channel.read(rs)
                content.channels[channel.id] = channel
        pos = body + length
    content.chunks.append((data, np.array(rows, dtype=np.int64).reshape(-1, 3)))


def _read_indexed(path: Path) -> _FileContent:
    content = _FileContent()
    with open(path, "rb") as f:
        reader = SeekingReader(f)
        summary = reader.get_summary()
        if summary is None:
            raise McapError("no summary section")
        content.schemas.update(summary.schemas)
        content.channels.update(summary.channels)
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(index.chunk_start_offset + 1 + 8)
            _walk_chunk(Chunk.read(ReadDataStream(f)), content)
        content.metadata = list(reader.iter_metadata())
        content.attachments = list(reader.iter_attachments())
    return content


def _read_stream(path: Path, why: str) -> _FileContent:
    """Forward scan that keeps every complete record and stops at the first damaged one."""
    content = _FileContent(recovered=True)
    reached_footer = False
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=True, record_size_limit=1 << 30).records:
                if isinstance(record, Chunk):
                    _walk_chunk(record, content)
                elif isinstance(record, Metadata):
                    content.metadata.append(record)
                elif isinstance(record, Attachment):
                    content.attachments.append(record)
                elif isinstance(record, Footer):
                    reached_footer = True
        except _DAMAGE as exc:
            detail = str(exc) or type(exc).__name__
            content.reason = (
                f"{path.name}: index unreadable ({why}); recovered "
                f"{len(content.chunks)} complete chunks, stopped near byte {f.tell()}: {detail}"
            )
    if reached_footer:
        content.reason = f"{path.name}: index unreadable ({why}); every chunk recovered"
    return content


def _read_file(path: Path) -> _FileContent:
    try:
        return _read_indexed(path)
    except _DAMAGE as exc:
        return _read_stream(path, str(exc) or type(exc).__name__)


def _gather(content: _FileContent, channel_id: int, size: int) -> bytes:
    """All payloads of one fixed-size channel, concatenated (numpy gather, no per-message copy)."""
    parts = []
    lane = np.arange(size, dtype=np.int64)
    for data, rows in content.chunks:
        sel = rows[rows[:, 0] == channel_id]
        if not len(sel):
            continue
        if (sel[:, 2] != size).any():
            raise RecorderError(f"/hil/cycle message of {sel[sel[:, 2] != size][0, 2]} bytes, expected {size}")
        buf = np.frombuffer(data, np.uint8)
        parts.append(buf[sel[:, 1:2] + lane].tobytes())
    return b"".join(parts)


def _layout_for(content: _FileContent, topic: str, path: Path) -> tuple[int, WireLayout] | None:
    for ch in content.channels.values():
        if ch.topic != topic:
            continue
        schema = content.schemas.get(ch.schema_id)
        text = schema.data.decode() if schema is not None else ""
        layout: WireLayout | None
        if topic == CAN_TOPIC:
            layout = can_layout()
        else:
            m = _Q_RE.search(text)
            layout = cycle_layout(int(m.group(1))) if m else None
        if layout is None or text != layout.schema_text:
            raise RecorderError(f"{path}: {topic} has a schema this hilctl cannot decode")
        return ch.id, layout
    return None


def _decode(content: _FileContent, path: Path) -> tuple[np.ndarray | None, np.ndarray | None, list[dict[str, Any]]]:
    cycles = frames = None
    found = _layout_for(content, CYCLE_TOPIC, path)
    if found is not None:
        ch_id, layout = found
        blob = _gather(content, ch_id, layout.payload_size)
        cycles = layout.decode_many(blob, len(blob) // layout.payload_size)
    found = _layout_for(content, CAN_TOPIC, path)
    if found is not None:
        ch_id, layout = found
        blob = _gather(content, ch_id, layout.payload_size)
        frames = layout.decode_many(blob, len(blob) // layout.payload_size)
    events: list[dict[str, Any]] = []
    ev_ids = {c.id for c in content.channels.values() if c.topic == EVENTS_TOPIC}
    for data, rows in content.chunks:
        for ch_id, off, length in rows.tolist():
            if ch_id in ev_ids:
                events.append(json.loads(data[off : off + length]))
    return cycles, frames, events


def read_log(path: Path | str | Sequence[Path | str]) -> RunLog:
    """Decode one run (a file, a segment of a rotated run, or an explicit list of segments)."""
    paths = resolve_segments(Path(path)) if isinstance(path, (str, Path)) else [Path(p) for p in path]
    if not paths:
        raise RecorderError("read_log: no files given")
    cycle_parts, frame_parts, events = [], [], []
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    reasons = []
    recovered = False
    for p in paths:
        try:
            content = _read_file(p)
        except (OSError, McapError) as exc:
            raise RecorderError(f"cannot read {p}: {exc}") from exc
        cycles, frames, evs = _decode(content, p)
        if cycles is not None:
            cycle_parts.append(cycles)
        if frames is not None:
            frame_parts.append(frames)
        events += evs
        for md in content.metadata:
            metadata.setdefault(md.name, {}).update(md.metadata)
        for att in content.attachments:
            attachments.setdefault(att.name, att.data)
        recovered = recovered or content.recovered
        if content.reason:
            reasons.append(content.reason)
    if not cycle_parts:  # no cycle chunk survived (or none was written): empty, if we know n
        n_joints = metadata.get("hilctl", {}).get("n_joints")
        if n_joints is None:
            raise RecorderError(f"{paths[0]}: no readable /hil/cycle channel")
        cycle_parts.append(np.empty(0, cycle_layout(int(n_joints)).dtype))
    events.sort(key=lambda e: (e.get("t_ns", 0), e.get("cycle", 0)))
    return RunLog(
        paths=paths,
        cycles=np.concatenate(cycle_parts),
        events=events,
        metadata=metadata,
        attachments=attachments,
        can_frames=np.concatenate(frame_parts) if frame_parts else None,
        recovered=recovered,
        truncated_reason="; ".join(reasons) if reasons else None,
    )
