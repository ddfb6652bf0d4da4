"""Read a run back: indexed MCAP reader first, forward stream recovery when the file was cut short.

Cycle records are decoded in bulk: chunks are decompressed, their message records walked once to
find the ``/hil/cycle`` payload offsets, and all payloads are gathered into one buffer that a
single ``np.frombuffer`` with the record's offset dtype turns into a structured array. Classic CAN
frames (``can_msgs/msg/Frame``, one payload size) are gathered the same way; the rare variable-size
messages (events on ``/rosout``, CAN FD frames) go through ``mcap_ros2``'s decoder.
"""

from __future__ import annotations

import bisect
import io
import json
import mmap
import os
import re
import stat
import struct
import zlib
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
from mcap.records import Attachment, Channel, Chunk, Metadata, Schema
from mcap.stream_reader import CRCValidationError
from mcap.well_known import MessageEncoding
from mcap_ros2.decoder import DecoderFactory

from hilctl.exceptions import RecorderError
from hilctl.recorder import ros2
from hilctl.recorder.record import CAN_SCHEMA_NAME, WireLayout, can_dtype, can_layout, cycle_layout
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
    recovered: bool = False  # True when a file was cut short or damaged records were skipped
    truncated_reason: str | None = None
    damaged_records: int = 0  # records (mostly chunks) skipped as damaged, over every file
    cycles_lost: int | None = None  # cycle records in damaged chunks, when a summary counted them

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
    damaged_records: int = 0
    cycles_lost: int = 0  # /hil/cycle messages the summary counts that no intact chunk holds
    expected_messages: dict[int, int] = field(default_factory=dict)  # per channel, from the summary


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


MAX_CHUNK_BYTES = 128 * 1024 * 1024
"""Largest decompressed chunk read (the recorder closes chunks at 64 MiB at most)."""
MAX_CHUNK_RATIO = 1024
"""Largest decompressed/compressed ratio of a chunk (cycle records compress 3-10x)."""
MAX_RECORD_BYTES = 256 * 1024 * 1024
"""Largest record read; a longer length field is damage (resynchronised past)."""
INFLATE_SLACK_BYTES = 16 * 1024 * 1024
INFLATE_FILE_RATIO = 16
"""A file inflates to at most ``INFLATE_SLACK_BYTES + INFLATE_FILE_RATIO * its size`` in all (a
hilctl log inflates about 2.5x): many chunks each under the per-chunk ratio cannot add up to a bomb."""
RECORDS_SLACK = 65536
RECORD_MIN_FILE_BYTES = 8
"""A file holds at most ``RECORDS_SLACK + size / RECORD_MIN_FILE_BYTES`` records in its chunks (a
hilctl log takes about 80 bytes of file per record): bounds the per-record work on a small file."""
MAX_EVENTS = 100_000
"""Events decoded per file at most (a run logs tens to thousands); the rest are counted as damage."""
_MAGIC = b"\x89MCAP0\r\n"
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4 + 8  # times, size, crc, compression length, records length
_u64 = struct.Struct("<Q").unpack_from
_u32 = struct.Struct("<I").unpack_from


def _decompress(chunk: Chunk, path: Path, budget: _Budget) -> bytes:
    """The chunk's records, with the declared size capped before any byte is inflated (zstd bombs)."""
    size, packed = chunk.uncompressed_size, len(chunk.data)
    if size > MAX_CHUNK_BYTES or size > MAX_CHUNK_RATIO * packed + 65536:
        raise RecorderError(
            f"{path}: a chunk declares {size} bytes from {packed} compressed (limits "
            f"{MAX_CHUNK_BYTES} bytes, ratio {MAX_CHUNK_RATIO}): refused as a decompression bomb"
        )
    budget.inflate(size)
    if chunk.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=size)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"chunk compression {chunk.compression!r} is not one hilctl writes")
    if len(data) != size:
        raise McapError(f"chunk inflated to {len(data)} bytes, declared {size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError("chunk CRC mismatch")
    return data


def _walk_chunk(chunk: Chunk, content: _FileContent, path: Path, budget: _Budget) -> None:
    """Decompress one chunk (CRC checked), register its schemas/channels, index its messages."""
    data = _decompress(chunk, path, budget)
    rows: list[tuple[int, int, int]] = []
    schemas: list[Schema] = []
    channels: list[Channel] = []
    pos, end = 0, len(data)
    unpack_h = struct.Struct("<H").unpack_from
    count, limit = 0, budget.records_left
    while pos + 9 <= end:
        count += 1
        if count > limit:
            budget.records(count)  # refuses: past what a file of this size can hold
        opcode = data[pos]
        (length,) = _u64(data, pos + 1)
        body = pos + 9
        if body + length > end:
            budget.records(count)
            raise McapError(f"record overruns its chunk at offset {pos}")
        if opcode == Opcode.MESSAGE:
            if length < 22:
                budget.records(count)
                raise McapError(f"message record of {length} bytes at offset {pos}")
            rows.append((unpack_h(data, body)[0], body + 22, length - 22))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            rs = ReadDataStream(io.BytesIO(data[body : body + length]))
            if opcode == Opcode.SCHEMA:
                schemas.append(Schema.read(rs))
            else:
                channels.append(Channel.read(rs))
        pos = body + length
    budget.records(count)  # charged before any damage verdict: a damaged chunk costs its records too
    if pos != end:
        raise McapError("chunk ends inside a record header")
    content.schemas.update((sc.id, sc) for sc in schemas)  # all or nothing: a damaged chunk adds none
    content.channels.update((ch.id, ch) for ch in channels)
    content.chunks.append((data, np.array(rows, dtype=np.int64).reshape(-1, 3)))


def _plausible_chunk(buf: mmap.mmap, pos: int) -> bool:
    """A chunk record starts at ``pos``: opcode, and length fields that add up exactly."""
    n = len(buf)
    if pos + 9 + _CHUNK_FIXED > n or buf[pos] != Opcode.CHUNK:
        return False
    (length,) = _u64(buf, pos + 1)
    if not _CHUNK_FIXED <= length <= min(MAX_RECORD_BYTES, n - pos - 9):
        return False
    (comp_len,) = _u32(buf, pos + 9 + 28)
    if comp_len > 16 or 28 + 4 + comp_len + 8 > length:
        return False
    (records_len,) = _u64(buf, pos + 9 + 32 + comp_len)
    return bool(28 + 4 + comp_len + 8 + records_len == length)


class _ChunkFinder:
    """Where reading resumes after damage: the next chunk the summary lists, else the next bytes that
    frame exactly as a chunk. Linear in the file however much of it is damaged: the summary's
    offsets are checked once, and the bytes are scanned once, forward, a block at a time (numpy)."""

    BLOCK = 1 << 20

    def __init__(self, buf: mmap.mmap, known: list[int]) -> None:
        self.buf = buf
        self.arr = np.frombuffer(buf, np.uint8)
        self.known = sorted({off for off in known if _plausible_chunk(buf, off)})
        self.found: list[int] = []  # plausible offsets in the bytes scanned so far, ascending
        self.scanned = 0  # bytes before this offset have been scanned

    def release(self) -> None:
        del self.arr

    def after(self, pos: int) -> int:
        """The first chunk offset beyond ``pos`` (the file's length when there is none)."""
        i = bisect.bisect_right(self.known, pos)
        if i < len(self.known):
            return self.known[i]
        n = len(self.buf)
        self.scanned = max(self.scanned, pos + 1)
        while True:
            j = bisect.bisect_right(self.found, pos)
            if j < len(self.found):
                return self.found[j]
            if self.scanned >= n:
                return n
            stop = min(n, self.scanned + self.BLOCK)
            self.found += self._scan(self.scanned, stop)
            self.scanned = stop

    def _field(self, offsets: np.ndarray, width: int) -> np.ndarray:
        """The little-endian unsigned field of ``width`` bytes at each offset."""
        raw = self.arr[offsets[:, None] + np.arange(width)]
        out: np.ndarray = raw.view(f"<u{width}").reshape(-1).astype(np.uint64)
        return out

    def _scan(self, start: int, stop: int) -> list[int]:
        """Offsets in [start, stop) where a chunk record frames exactly (``_plausible_chunk``, vectorised)."""
        n = len(self.buf)
        cand = np.flatnonzero(self.arr[start:stop] == Opcode.CHUNK).astype(np.int64) + start
        cand = cand[cand + 9 + _CHUNK_FIXED <= n]
        length = self._field(cand + 1, 8)
        room = (n - cand - 9).astype(np.uint64)
        ok = (length >= _CHUNK_FIXED) & (length <= np.minimum(room, MAX_RECORD_BYTES))
        cand, length = cand[ok], length[ok]
        comp_len = self._field(cand + 9 + 28, 4)
        ok = (comp_len <= 16) & (comp_len + 40 <= length)
        cand, length, comp_len = cand[ok], length[ok], comp_len[ok]
        records_len = self._field(cand + 9 + 32 + comp_len.astype(np.int64), 8)
        found: list[int] = cand[records_len == length - 40 - comp_len].tolist()
        return found


class _Budget:
    """What one file may still inflate to and hold (``INFLATE_*``, ``RECORDS_*``); refused past it."""

    def __init__(self, path: Path, size: int) -> None:
        self.path = path
        self.bytes_left = INFLATE_SLACK_BYTES + INFLATE_FILE_RATIO * size
        self.records_left = RECORDS_SLACK + size // RECORD_MIN_FILE_BYTES

    def inflate(self, declared: int) -> None:
        self.bytes_left -= declared
        if self.bytes_left < 0:
            raise RecorderError(
                f"{self.path}: its chunks inflate to more than {INFLATE_FILE_RATIO}x the file "
                f"(+{INFLATE_SLACK_BYTES} bytes): refused as a decompression bomb"
            )

    def records(self, count: int) -> None:
        self.records_left -= count
        if self.records_left < 0:
            raise RecorderError(f"{self.path}: more records than a file of its size can hold: refused")


def _take(opcode: int, body: bytes, content: _FileContent, path: Path, budget: _Budget) -> None:
    rs = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.CHUNK:
        _walk_chunk(Chunk.read(rs), content, path, budget)
    elif opcode == Opcode.SCHEMA:
        schema = Schema.read(rs)
        content.schemas[schema.id] = schema
    elif opcode == Opcode.CHANNEL:
        channel = Channel.read(rs)
        content.channels[channel.id] = channel
    elif opcode == Opcode.METADATA:
        content.metadata.append(Metadata.read(rs))
    elif opcode == Opcode.ATTACHMENT:
        content.attachments.append(Attachment.read(rs))


def _summary(f: io.BufferedReader) -> tuple[list[int], dict[int, int], str | None]:
    """(chunk offsets, message count per channel, why not) from the summary section, if it survives."""
    try:
        f.seek(0)
        summary = SeekingReader(f).get_summary()
    except _DAMAGE as exc:
        return [], {}, str(exc) or type(exc).__name__
    if summary is None:
        return [], {}, "no summary section"
    counts = dict(summary.statistics.channel_message_counts) if summary.statistics is not None else {}
    return sorted(c.chunk_start_offset for c in summary.chunk_indexes), counts, None


def _open_regular(path: Path) -> io.BufferedReader:
    """Open without blocking (a FIFO would hang ``open``) and refuse anything but a regular file."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise RecorderError(f"{path}: not a regular file (a FIFO, device or folder is never read)")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def _scan_records(
    buf: mmap.mmap,
    pos: int,
    content: _FileContent,
    path: Path,
    budget: _Budget,
    finder: _ChunkFinder,
    damaged_at: list[int],
) -> tuple[int, bool]:
    """One forward pass over the records from ``pos``; (where it stopped, whether at a footer)."""
    n, footer = len(buf), False
    while pos + 9 <= n and not footer:
        opcode = buf[pos]
        (length,) = _u64(buf, pos + 1)
        end = pos + 9 + length
        if not (0 < opcode <= 0x10 and length <= MAX_RECORD_BYTES and end <= n):
            damaged_at.append(pos)  # the framing itself is broken: resynchronise
            pos = finder.after(pos)
            continue
        try:
            _take(opcode, buf[pos + 9 : end], content, path, budget)
        except _DAMAGE:
            damaged_at.append(pos)  # framing intact, content bad: skip exactly this record
        footer = opcode == Opcode.FOOTER
        pos = end
        if footer and pos + len(_MAGIC) < n:  # more after the closing magic: a rescue appended
            footer, pos = False, pos + len(_MAGIC)
    return pos, footer


def _read_file(path: Path) -> _FileContent:
    """Every intact record of one file; damaged chunks are skipped and counted, not the end of the read."""
    content = _FileContent()
    with _open_regular(path) as f:
        if os.fstat(f.fileno()).st_size < len(_MAGIC) or f.read(len(_MAGIC)) != _MAGIC:
            raise RecorderError(f"{path}: not an MCAP file (bad magic)")
        known, expected, why = _summary(f)
        size = os.fstat(f.fileno()).st_size
        budget = _Budget(path, size)
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            finder = _ChunkFinder(buf, known)
            damaged_at: list[int] = []
            try:
                pos, footer = _scan_records(buf, len(_MAGIC), content, path, budget, finder, damaged_at)
            finally:
                finder.release()  # the map cannot close while numpy views it
    content.damaged_records = len(damaged_at)
    content.expected_messages = expected
    truncated = not footer
    if damaged_at or truncated or why is not None:
        content.recovered = True
        parts = []
        if why is not None:
            parts.append(f"index unreadable ({why})")
        if damaged_at:
            parts.append(f"skipped {len(damaged_at)} damaged records (first at byte {damaged_at[0]})")
        if truncated:
            parts.append(f"file ends without a footer near byte {pos}")
        parts.append(f"recovered {len(content.chunks)} intact chunks")
        content.reason = f"{path.name}: " + "; ".join(parts)
    return content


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


def _decode_fixed(content: _FileContent, ch_id: int, layout: WireLayout) -> np.ndarray:
    blob = _gather(content, ch_id, layout.payload_size)
    count = len(blob) // layout.payload_size
    return layout.decode_many(blob, count) if count else np.empty(0, layout.dtype)


def _cycles(content: _FileContent, path: Path) -> np.ndarray | None:
    for ch, schema in _channels(content, CYCLE_TOPIC):
        text = schema.data.decode("utf-8", "replace") if schema is not None else ""
        m = _Q_RE.search(text)
        layout = cycle_layout(int(m.group(1))) if m else None
        if layout is None or text != layout.schema_text:
            raise RecorderError(f"{path}: {CYCLE_TOPIC} has a schema this hilctl cannot decode")
        cycles = _decode_fixed(content, ch.id, layout)
        content.cycles_lost = max(0, content.expected_messages.get(ch.id, 0) - len(cycles))
        return cycles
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
            parts.append(_decode_fixed(content, ch.id, can_layout()))
        else:
            raise RecorderError(f"{path}: {ch.topic} has a schema this hilctl cannot decode ({name!r})")
    if not parts:
        return None
    frames = np.concatenate(parts)
    return frames[np.argsort(frames["t_ns"], kind="stable")]


def _event_json(text: bytes | str, content: _FileContent) -> dict[str, Any] | None:
    """One event's JSON; undecodable text (a chunk without a CRC) is skipped and counted."""
    try:
        event = json.loads(text)
    except ValueError:
        content.damaged_records += 1
        return None
    return event if isinstance(event, dict) else None


def _events(content: _FileContent) -> list[dict[str, Any]]:
    """hilctl's events: the JSON text of its ``/rosout`` messages (``/hil/events`` in older logs)."""
    texts: list[bytes | str] = []
    budget = MAX_EVENTS
    for ch, schema in _channels(content, EVENTS_TOPIC, LEGACY_EVENTS_TOPIC):
        if ch.topic == LEGACY_EVENTS_TOPIC:
            texts += list(_payloads(content, ch.id))
        elif schema is not None and schema.name == ros2.LOG:
            decode = _DECODERS.decoder_for(MessageEncoding.CDR, schema)
            assert decode is not None
            for payload in _payloads(content, ch.id):
                budget -= 1
                if budget < 0:  # past MAX_EVENTS: counted, not decoded
                    content.damaged_records += 1
                    continue
                try:
                    log = decode(payload)
                except Exception:
                    content.damaged_records += 1
                    continue
                if log.name.startswith("hilctl."):
                    texts.append(log.msg)
    return [e for e in (_event_json(t, content) for t in texts) if e is not None]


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
    damaged, lost, counted = 0, 0, True
    for p in paths:
        try:
            content = _read_file(p)
        except (OSError, McapError) as exc:
            raise RecorderError(f"cannot read {p}: {exc}") from exc
        cycles, frames, evs = _cycles(content, p), _frames(content, p), _events(content)
        damaged += content.damaged_records
        lost += content.cycles_lost
        counted = counted and bool(content.expected_messages)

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
        if content.cycles_lost:
            reasons.append(f"{p.name}: {content.cycles_lost} cycle records lost in damaged chunks")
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
        damaged_records=damaged,
        cycles_lost=lost if counted else None,
    )
