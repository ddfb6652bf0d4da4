"""Read a run back: indexed MCAP reader first, forward stream recovery when the file was cut short.

Cycle records are decoded in bulk: chunks are decompressed, their message records walked once to
find the ``/hil/cycle`` payload offsets, and all payloads are gathered into one buffer that a
single ``np.frombuffer`` with the record's offset dtype turns into a structured array. Classic CAN
frames (``can_msgs/msg/Frame``, one payload size) are gathered the same way; the rare variable-size
messages (events on ``/rosout``, CAN FD frames) go through ``mcap_ros2``'s decoder.
"""

from __future__ import annotations

import io
import json
import re
import struct
from collections.abc import Iterator, Sequence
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
from mcap.well_known import MessageEncoding
from mcap_ros2.decoder import DecoderFactory

from hilctl.exceptions import RecorderError
from hilctl.recorder import ros2
from hilctl.recorder.record import CAN_SCHEMA_NAME, can_dtype, can_layout, cycle_layout
from hilctl.recorder.writer import (
    CAN_FD_TOPIC,
    CAN_TOPIC,
    CYCLE_TOPIC,
    EVENTS_TOPIC,
    LEGACY_EVENTS_TOPIC,
)

#: what a damaged or cut-off file raises inside the mcap library and the decompressor
_DAMAGE = (McapError, struct.error, ValueError, EOFError, zstandard.ZstdError, CRCValidationError)
_SEGMENT_RE = re.compile(r"^(?P<stem>.+)-(?P<index>\d{3})\.mcap$")
_Q_RE = re.compile(r"^float64\[(\d+)\] q$", re.MULTILINE)
#: decoders for the rare variable-size messages (events, CAN FD frames)
_DECODERS = DecoderFactory()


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
            topic = content.channels[channel_id].topic
            raise RecorderError(f"{topic} message of {sel[sel[:, 2] != size][0, 2]} bytes, expected {size}")
        buf = np.frombuffer(data, np.uint8)
        parts.append(buf[sel[:, 1:2] + lane].tobytes())
    return b"".join(parts)


def _payloads(content: _FileContent, channel_id: int) -> Iterator[bytes]:
    """The payloads of one channel in file order, one by one (for rare, variable-size messages)."""
    for data, rows in content.chunks:
        for ch_id, off, length in rows.tolist():
            if ch_id == channel_id:
                yield data[off : off + length]


def _channels(content: _FileContent, *topics: str) -> Iterator[tuple[Channel, Schema | None]]:
    for ch in content.channels.values():
        if ch.topic in topics:
            yield ch, content.schemas.get(ch.schema_id)


def _cycles(content: _FileContent, path: Path) -> np.ndarray | None:
    for ch, schema in _channels(content, CYCLE_TOPIC):
        text = schema.data.decode() if schema is not None else ""
        m = _Q_RE.search(text)
        layout = cycle_layout(int(m.group(1))) if m else None
        if layout is None or text != layout.schema_text:
            raise RecorderError(f"{path}: {CYCLE_TOPIC} has a schema this hilctl cannot decode")
        blob = _gather(content, ch.id, layout.payload_size)
        return layout.decode_many(blob, len(blob) // layout.payload_size)
    return None


def _frames(content: _FileContent, path: Path) -> np.ndarray | None:
    """CAN frames of every CAN channel as ``can_dtype()`` records, in time order."""
    parts = []
    for ch, schema in _channels(content, CAN_TOPIC, CAN_FD_TOPIC):
        name = schema.name if schema is not None else ""
        if name == ros2.CAN_FRAME:
            fixed = ros2.can_frame_layout()
            blob = _gather(content, ch.id, fixed.dtype.itemsize)
            wire = fixed.decode_many(blob, len(blob) // fixed.dtype.itemsize)
            out = np.zeros(len(wire), can_dtype())
            out["t_ns"] = wire["sec"].astype(np.int64) * 1_000_000_000 + wire["nanosec"]
            out["arbitration_id"], out["is_extended"] = wire["id"], wire["is_extended"]
            out["is_rx"] = wire["frame_id"] == ros2.FRAME_ID_RX.encode()
            out["length"], out["data"][:, : ros2.CLASSIC_DATA_MAX] = wire["dlc"], wire["data"]
            parts.append(out)
        elif name == ros2.CAN_FD_FRAME and schema is not None:
            decode = _DECODERS.decoder_for(MessageEncoding.CDR, schema)
            assert decode is not None
            msgs = [decode(p) for p in _payloads(content, ch.id)]
            out = np.zeros(len(msgs), can_dtype())
            for rec, m in zip(out, msgs):
                rec["t_ns"] = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                rec["arbitration_id"], rec["is_extended"], rec["is_fd"] = m.id, m.is_extended, 1
                rec["is_rx"], rec["length"] = m.header.frame_id == ros2.FRAME_ID_RX, m.len
                rec["data"][: m.len] = np.frombuffer(m.data, np.uint8)
            parts.append(out)
        elif name == CAN_SCHEMA_NAME:  # logs before the ROS 2 messages
            legacy = can_layout()
            blob = _gather(content, ch.id, legacy.payload_size)
            parts.append(legacy.decode_many(blob, len(blob) // legacy.payload_size))
        else:
            raise RecorderError(f"{path}: {ch.topic} has a schema this hilctl cannot decode ({name!r})")
    if not parts:
        return None
    frames = np.concatenate(parts)
    return frames[np.argsort(frames["t_ns"], kind="stable")]


def _events(content: _FileContent) -> list[dict[str, Any]]:
    """hilctl's events: the JSON text of its ``/rosout`` messages (``/hil/events`` in older logs)."""
    events: list[dict[str, Any]] = []
    for ch, schema in _channels(content, EVENTS_TOPIC, LEGACY_EVENTS_TOPIC):
        if ch.topic == LEGACY_EVENTS_TOPIC:
            events += [json.loads(p) for p in _payloads(content, ch.id)]
        elif schema is not None and schema.name == ros2.LOG:
            decode = _DECODERS.decoder_for(MessageEncoding.CDR, schema)
            assert decode is not None
            logs = (decode(p) for p in _payloads(content, ch.id))
            events += [json.loads(lg.msg) for lg in logs if lg.name.startswith("hilctl.")]
    return events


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
        cycles, frames, evs = _cycles(content, p), _frames(content, p), _events(content)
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
