"""The writer process: drains the shared-memory rings into zstd-chunked MCAP segment files.

Runs in its own interpreter (spawned by ``Recorder.start``) so chunk compression never holds the
control loop's GIL. It finishes the file cleanly when the control process asks (stop word in the
ring), on SIGTERM, and when the control process dies (its parent pid changes); SIGINT is ignored
because the control process owns Ctrl-C and will ask.
"""

from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

import hilctl
from hilctl.recorder.options import EVENT_KINDS, RecorderOptions
from hilctl.recorder.record import WireLayout, can_layout, cycle_layout
from hilctl.recorder.ring import ShmRing

CYCLE_TOPIC = "/hil/cycle"
EVENTS_TOPIC = "/hil/events"
CAN_TOPIC = "/hil/can"
LOG_FILE_MODE = 0o640  # owner writes, the owner's group may analyse, nobody else reads
PROFILE_ATTACHMENT = "profile.yaml"
#: metadata record names
META_RUN = "hilctl"
META_RESULT = "hilctl.result"

EVENT_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "hilctl.Event",
    "type": "object",
    "properties": {
        "t_ns": {"type": "integer", "description": "log time, Unix-epoch ns"},
        "cycle": {"type": "integer", "description": "cycle index when the event happened"},
        "kind": {"type": "string", "enum": list(EVENT_KINDS)},
    },
    "required": ["t_ns", "cycle", "kind"],
    "additionalProperties": True,
}

_BATCH = 4096
_IDLE_SLEEP_S = 0.002


def event_dtype(json_max: int) -> np.dtype:
    """One event slot in the event ring: its log time, cycle and JSON text (NUL-padded)."""
    return np.dtype([("t_ns", "<i8"), ("cycle", "<u8"), ("json", f"S{json_max}")])


def segment_path(out_dir: Path, deployment_id: str, index: int, rotating: bool) -> Path:
    """``<id>.mcap`` for a single file, ``<id>-001.mcap``, ``<id>-002.mcap``... when rotating."""
    return out_dir / (f"{deployment_id}-{index:03d}.mcap" if rotating else f"{deployment_id}.mcap")


@dataclass(frozen=True)
class WriterSpec:
    """Everything the writer process needs (picklable: crosses the spawn boundary)."""

    out_dir: Path
    deployment_id: str
    n_joints: int
    metadata: dict[str, str]
    profile_yaml: str
    options: RecorderOptions
    parent_pid: int
    cycle_ring: str
    event_ring: str
    event_json_max: int
    can_ring: str | None = None
    start_ns: int = 0


@dataclass
class _Segment:
    """One open MCAP file and its channel ids."""

    path: Path
    stream: IO[bytes]
    mcap: Writer
    cycle_ch: int
    events_ch: int
    can_ch: int | None
    first_t_ns: int | None = None


@dataclass
class _State:
    stop_reason: str | None = None
    segments: list[Path] = field(default_factory=list)
    cycles: int = 0
    events: int = 0
    frames: int = 0


class _SegmentWriter:
    """Owns the current segment; rotates by log time or size; writes metadata into each."""

    def __init__(self, spec: WriterSpec) -> None:
        self.spec = spec
        self.opts = spec.options
        self.cycle_layout: WireLayout = cycle_layout(spec.n_joints)
        self.can_layout: WireLayout | None = can_layout() if spec.can_ring else None
        self.state = _State()
        self.seg = self._open(1)

    def _open(self, index: int) -> _Segment:
        path = segment_path(self.spec.out_dir, self.spec.deployment_id, index, self.opts.rotating)
        # 0640 and O_NOFOLLOW: a log holds the profile and host info, and a planted symlink must not
        # turn a (root) daemon's log into a write to another file; fchmod also tightens a reused name
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_CLOEXEC, LOG_FILE_MODE)
        os.fchmod(fd, LOG_FILE_MODE)
        stream = os.fdopen(fd, "wb")
        w = Writer(stream, chunk_size=self.opts.chunk_size_bytes, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"hilctl/{hilctl.__version__}")
        cl = self.cycle_layout
        cycle_schema = w.register_schema(cl.schema_name, SchemaEncoding.ROS2, cl.schema_text.encode())
        cycle_ch = w.register_channel(CYCLE_TOPIC, MessageEncoding.CDR, cycle_schema)
        ev_schema = w.register_schema(
            "hilctl.Event", SchemaEncoding.JSONSchema, json.dumps(EVENT_SCHEMA).encode()
        )
        events_ch = w.register_channel(EVENTS_TOPIC, MessageEncoding.JSON, ev_schema)
        can_ch = None
        if self.can_layout is not None:
            can_schema = w.register_schema(
                self.can_layout.schema_name, SchemaEncoding.ROS2, self.can_layout.schema_text.encode()
            )
            can_ch = w.register_channel(CAN_TOPIC, MessageEncoding.CDR, can_schema)
        meta = dict(self.spec.metadata, segment=str(index))
        w.add_metadata(META_RUN, meta)
        w.add_attachment(
            create_time=self.spec.start_ns,
            log_time=self.spec.start_ns,
            name=PROFILE_ATTACHMENT,
            media_type="application/yaml",
            data=self.spec.profile_yaml.encode(),
        )
        w.flush()  # type: ignore[no-untyped-call]
        self.state.segments.append(path)
        return _Segment(path, stream, w, cycle_ch, events_ch, can_ch)

    def _maybe_rotate(self, t_ns: int) -> None:
        seg = self.seg
        if seg.first_t_ns is None:
            seg.first_t_ns = t_ns
            return
        too_old = (
            self.opts.segment_max_s is not None
            and t_ns - seg.first_t_ns >= self.opts.segment_max_s * 1e9
        )
        too_big = (
            self.opts.segment_max_bytes is not None
            and seg.stream.tell() >= self.opts.segment_max_bytes
        )
        if too_old or too_big:
            self._close(seg, final=None)
            self.seg = self._open(len(self.state.segments) + 1)
            self.seg.first_t_ns = t_ns

    def write_cycles(self, recs: np.ndarray) -> None:
        payloads = self.cycle_layout.encode_many(recs)
        rotating = self.opts.rotating
        add = self.seg.mcap.add_message
        ch = self.seg.cycle_ch
        for t_ns, cyc, data in zip(recs["t_ns"].tolist(), recs["cycle"].tolist(), payloads):
            if rotating:
                self._maybe_rotate(t_ns)
                add, ch = self.seg.mcap.add_message, self.seg.cycle_ch
            add(ch, log_time=t_ns, data=data, publish_time=t_ns, sequence=cyc & 0xFFFFFFFF)
        self.state.cycles += len(recs)

    def write_events(self, evs: np.ndarray) -> None:
        for t_ns, cyc, text in zip(evs["t_ns"].tolist(), evs["cycle"].tolist(), evs["json"].tolist()):
            self.seg.mcap.add_message(
                self.seg.events_ch, log_time=t_ns, data=text, publish_time=t_ns,
                sequence=cyc & 0xFFFFFFFF,
            )
        self.state.events += len(evs)

    def write_frames(self, frames: np.ndarray) -> None:
        assert self.can_layout is not None and self.seg.can_ch is not None
        payloads = self.can_layout.encode_many(frames)
        add, ch = self.seg.mcap.add_message, self.seg.can_ch
        for seq, (t_ns, data) in enumerate(zip(frames["t_ns"].tolist(), payloads), self.state.frames):
            add(ch, log_time=t_ns, data=data, publish_time=t_ns, sequence=seq & 0xFFFFFFFF)
        self.state.frames += len(frames)

    def flush(self) -> None:
        self.seg.mcap.flush()  # type: ignore[no-untyped-call]

    def _close(self, seg: _Segment, final: dict[str, str] | None) -> None:
        if final is not None:
            seg.mcap.add_metadata(META_RESULT, final)
        seg.mcap.finish()  # type: ignore[no-untyped-call]
        seg.stream.flush()
        os.fsync(seg.stream.fileno())
        seg.stream.close()

    def finish(self, final: dict[str, str]) -> None:
        self._close(self.seg, final)


def writer_main(spec: WriterSpec) -> None:
    """Entry point of the writer process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    state_box: dict[str, Any] = {"sigterm": False}

    def _on_term(signum: int, frame: object) -> None:
        state_box["sigterm"] = True

    signal.signal(signal.SIGTERM, _on_term)
    if spec.options.writer_nice:
        try:
            os.nice(spec.options.writer_nice)
        except OSError:
            pass
    cycles = ShmRing.attach(spec.cycle_ring, cycle_layout(spec.n_joints).dtype)
    events = ShmRing.attach(spec.event_ring, event_dtype(spec.event_json_max))
    frames = ShmRing.attach(spec.can_ring, can_layout().dtype) if spec.can_ring else None
    rings = [r for r in (cycles, events, frames) if r is not None]
    sw = _SegmentWriter(spec)
    cycles.mark_ready()
    reason = "finished"
    parent_died = False
    try:
        last_flush = time.monotonic()
        dirty = False
        while True:
            stopping = cycles.stop_requested or state_box["sigterm"]
            parent_died = os.getppid() != spec.parent_pid
            busy = False
            batch = cycles.pop_many(_BATCH)
            if len(batch):
                sw.write_cycles(batch)
                busy = len(batch) == _BATCH
            evs = events.pop_many(_BATCH)
            if len(evs):
                sw.write_events(evs)
            if frames is not None:
                fr = frames.pop_many(_BATCH)
                if len(fr):
                    sw.write_frames(fr)
                    busy = busy or len(fr) == _BATCH
            dirty = dirty or bool(len(batch) or len(evs))
            now = time.monotonic()
            if dirty and now - last_flush >= spec.options.flush_interval_s:
                sw.flush()
                last_flush, dirty = now, False
            if (stopping or parent_died) and not any(len(r) for r in rings):
                if parent_died and not cycles.stop_requested:
                    reason = "control process died"
                elif state_box["sigterm"] and not cycles.stop_requested:
                    reason = "writer terminated (SIGTERM)"
                break
            if not busy:
                time.sleep(_IDLE_SLEEP_S)
    except BaseException as exc:
        reason = f"writer error: {exc!r}"
        raise
    finally:
        final = {
            "clean": "true" if reason == "finished" else "false",
            "reason": reason,
            "records_written": str(sw.state.cycles),
            "records_dropped": str(cycles.dropped),
            "events_written": str(sw.state.events),
            "events_dropped": str(events.dropped),
            "can_frames_written": str(sw.state.frames),
            "can_frames_dropped": str(frames.dropped if frames is not None else 0),
            "segments": str(len(sw.state.segments)),
        }
        sw.finish(final)
        for ring in rings:
            ring.close()
            if parent_died:
                ring.unlink()  # the creator cannot any more
