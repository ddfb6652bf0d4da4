"""The writer process: drains the shared-memory rings into zstd-chunked MCAP segment files.

Runs in its own interpreter (spawned by ``Recorder.start``) so chunk compression never holds the
control loop's GIL. It finishes the file cleanly when the control process asks (stop word in the
ring), on SIGTERM, and when the control process dies (its parent pid changes, and the kernel sends
SIGUSR1 then); SIGINT is ignored because the control process owns Ctrl-C and will ask.

What a killed writer can lose is bounded: the file is flushed every ``flush_interval_s`` (0.1 s)
and at once after a ``fault`` or ``state`` event, and the control process appends whatever the
rings still hold when it finds the writer dead (``rescue``).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer

import hilctl
from hilctl.lifetime import die_with_parent
from hilctl.recorder import native, ros2, tf
from hilctl.recorder.appender import MessageAppender
from hilctl.recorder.live import decimate, open_live
from hilctl.recorder.msgdefs import full_text
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.record import WireLayout, can_dtype, cycle_layout
from hilctl.recorder.ring import ShmRing

CYCLE_TOPIC = "/hil/cycle"
#: events as ``rcl_interfaces/msg/Log`` (JSON text in ``msg``); older logs have ``/hil/events``
EVENTS_TOPIC = "/rosout"
LEGACY_EVENTS_TOPIC = "/hil/events"
#: classic frames as ``can_msgs/msg/Frame``; CAN FD frames as ``ros2_socketcan_msgs/msg/FdFrame``
CAN_TOPIC = "/hil/can"
CAN_FD_TOPIC = "/hil/can_fd"
LOG_FILE_MODE = 0o640  # owner writes, the owner's group may analyse, nobody else reads
PROFILE_ATTACHMENT = "profile.yaml"
#: metadata record names
META_RUN = "hilctl"
META_RESULT = "hilctl.result"

#: how the control process's final driver-counters event starts (``Recorder.event`` writes this order)
DRIVER_EVENT_TAG = b'"kind":"driver"'
#: events flushed to the file as soon as they are written: what a fault or a safe state was
URGENT_EVENT_TAGS = (b'"kind":"fault"', b'"kind":"state"')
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
    #: the arm's URDF: attachment ``robot.urdf`` and ``/robot_description`` ("" = none)
    urdf: str = ""


#: one topic's messages from a batch of records: (topic, rows published or None = all, payloads)
Encoded = list[tuple[str, list[bool] | None, list[bytes]]]


@dataclass
class _Segment:
    """One open MCAP file, its channel ids by topic and its message appender (the records' path)."""

    path: Path
    stream: IO[bytes]
    mcap: Writer
    channels: dict[str, int]
    append: MessageAppender
    first_t_ns: int | None = None


@dataclass
class _State:
    stop_reason: str | None = None
    segments: list[Path] = field(default_factory=list)
    cycles: int = 0
    events: int = 0
    frames: int = 0
    driver_json: str | None = None  # the last "driver" event: counters for the result metadata


class _SegmentWriter:
    """Owns the current segment; rotates by log time or size; writes metadata into each.

    Every channel is CDR with a ``ros2msg`` schema and rosbag2's ``offered_qos_profiles``, under
    the ``ros2`` profile: what rosbag2's MCAP plugin writes, so ROS 2 readers accept the file.
    """

    def __init__(self, spec: WriterSpec, append_to: Path | None = None) -> None:
        self.spec = spec
        self.opts = spec.options
        self._append_to = append_to  # a rescue: one more MCAP after the end of this file, no rotation
        self.cycle_layout: WireLayout = cycle_layout(spec.n_joints)
        names = ros2.joint_names(spec.metadata, spec.n_joints)
        self.joint_state = ros2.joint_state_layout(names)
        self.joint_states = native.joint_states_layout(names)
        self.topics = {  # topic -> (message type, QoS)
            CYCLE_TOPIC: (self.cycle_layout.schema_name, ros2.DEFAULT_QOS),
            **dict.fromkeys(ros2.JOINT_STATE_TOPICS, (ros2.JOINT_STATE, ros2.DEFAULT_QOS)),
            native.JOINTS_TOPIC: (native.JOINT_STATES, ros2.DEFAULT_QOS),
            EVENTS_TOPIC: (ros2.LOG, ros2.ROSOUT_QOS),
        }
        #: /tf from the URDF and each kept cycle's q (decimated to tf.TF_RATE_HZ of log time)
        self.tf = tf.TfEncoder(spec.urdf, names) if spec.urdf else None
        self._tf_period_ns, self._tf_bin = round(1e9 / tf.TF_RATE_HZ), -1
        if spec.urdf:
            self.topics[native.ROBOT_DESCRIPTION_TOPIC] = (native.STRING, native.ROBOT_DESCRIPTION_QOS)
            self.topics[tf.TF_TOPIC] = (tf.TF, ros2.DEFAULT_QOS)
        if spec.can_ring:
            self.topics[CAN_TOPIC] = (ros2.CAN_FRAME, ros2.DEFAULT_QOS)
            self.topics[CAN_FD_TOPIC] = (ros2.CAN_FD_FRAME, ros2.DEFAULT_QOS)
        self.state = _State()
        self.seg = self._open(1)

    def schema_text(self, type_name: str) -> str:
        if type_name == self.cycle_layout.schema_name:
            return self.cycle_layout.schema_text
        return full_text(type_name)

    def _open(self, index: int) -> _Segment:
        if self._append_to is not None:
            path = self._append_to
            fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW | os.O_CLOEXEC)
            os.lseek(fd, 0, os.SEEK_END)  # offsets in the appended index are the file's
        else:
            path = segment_path(self.spec.out_dir, self.spec.deployment_id, index, self.opts.rotating)
            # 0640 and O_NOFOLLOW: a log holds the profile and host info, and a planted symlink must not
            # turn a (root) daemon's log into a write to another file; O_EXCL: two runs never share a log
            flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
            fd = os.open(path, flags, LOG_FILE_MODE)
            os.fchmod(fd, LOG_FILE_MODE)
        stream = os.fdopen(fd, "wb")
        w = Writer(stream, chunk_size=self.opts.chunk_size_bytes, compression=CompressionType.ZSTD)
        w.start(profile=Profile.ROS2, library=f"hilctl/{hilctl.__version__}")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, (type_name, qos) in self.topics.items():
            if type_name not in schemas:
                text = self.schema_text(type_name).encode()
                schemas[type_name] = w.register_schema(type_name, SchemaEncoding.ROS2, text)
            channels[topic] = w.register_channel(
                topic, MessageEncoding.CDR, schemas[type_name], {"offered_qos_profiles": qos}
            )
        meta = dict(self.spec.metadata, segment=str(index))
        w.add_metadata(META_RUN, meta)
        w.add_attachment(
            create_time=self.spec.start_ns,
            log_time=self.spec.start_ns,
            name=PROFILE_ATTACHMENT,
            media_type="application/yaml",
            data=self.spec.profile_yaml.encode(),
        )
        if self.spec.urdf:
            t0 = self.spec.start_ns
            urdf = self.spec.urdf.encode()
            w.add_attachment(t0, t0, native.URDF_ATTACHMENT, "application/xml", urdf)
            data = native.encode_string(self.spec.urdf)
            w.add_message(channels[native.ROBOT_DESCRIPTION_TOPIC], log_time=t0, data=data, publish_time=t0)
        w.flush()  # type: ignore[no-untyped-call]
        self.state.segments.append(path)
        return _Segment(path, stream, w, channels, MessageAppender(w))

    def _maybe_rotate(self, t_ns: int) -> None:
        seg = self.seg
        if seg.first_t_ns is None:
            seg.first_t_ns = t_ns
            return
        too_old = self.opts.segment_max_s is not None and t_ns - seg.first_t_ns >= self.opts.segment_max_s * 1e9
        too_big = self.opts.segment_max_bytes is not None and seg.stream.tell() >= self.opts.segment_max_bytes
        if too_old or too_big:
            self._close(seg, final=None)
            self.seg = self._open(len(self.state.segments) + 1)
            self.seg.first_t_ns = t_ns

    def encode_cycles(self, recs: np.ndarray, tf_rows: np.ndarray | None = None) -> Encoded:
        """Every message a batch of records gives: ``/hil/cycle``, ``/hil/joints``, the JointState
        topics, and ``/tf`` for the ``tf_rows`` (None = every record)."""
        count = len(recs)
        encoded: Encoded = [
            (CYCLE_TOPIC, None, self.cycle_layout.encode_many(recs)),
            (native.JOINTS_TOPIC, None, self.joint_states.encode_many(count, native.joint_states_columns(recs))),
        ]
        for topic, (columns, mask) in ros2.joint_state_columns(recs).items():
            if mask.all():
                encoded.append((topic, None, self.joint_state.encode_many(count, columns)))
            elif mask.any():
                sel = {k: v[mask] for k, v in columns.items()}
                encoded.append((topic, mask.tolist(), self.joint_state.encode_many(int(mask.sum()), sel)))
        if self.tf is not None and (tf_rows is None or tf_rows.any()):
            kept = recs if tf_rows is None else recs[tf_rows]
            rows = None if tf_rows is None else tf_rows.tolist()
            encoded.append((tf.TF_TOPIC, rows, self.tf.encode(kept["t_ns"], kept["q"])))
        return encoded

    def write_cycles(self, recs: np.ndarray) -> None:
        """Each record's messages (``encode_cycles``), interleaved in time order."""
        tf_rows, self._tf_bin = decimate(recs["t_ns"], self._tf_period_ns, self._tf_bin)
        derived = [(topic, rows, iter(payloads)) for topic, rows, payloads in self.encode_cycles(recs, tf_rows)]
        rotating = self.opts.rotating
        add, chs = self.seg.append.add, self.seg.channels
        seqs = (recs["cycle"] & 0xFFFFFFFF).tolist()
        for i, (t_ns, seq) in enumerate(zip(recs["t_ns"].tolist(), seqs)):
            if rotating and self._append_to is None:
                self._maybe_rotate(t_ns)
                add, chs = self.seg.append.add, self.seg.channels
            for topic, rows, payloads in derived:
                if rows is None or rows[i]:
                    add(chs[topic], t_ns, next(payloads), t_ns, seq)
        self.state.cycles += len(recs)

    def write_events(self, evs: np.ndarray) -> list[tuple[int, bytes]]:
        """Each event as an ``rcl_interfaces/msg/Log`` on ``/rosout``, its JSON text as ``msg``;
        returns (log time, payload) of each for the live view. A fault or state event is flushed
        to the file before this returns."""
        written = []
        urgent = False
        for t_ns, cyc, text in zip(evs["t_ns"].tolist(), evs["cycle"].tolist(), evs["json"].tolist()):
            urgent = urgent or any(tag in text for tag in URGENT_EVENT_TAGS)
            if DRIVER_EVENT_TAG in text:  # the driver's final counters also go in the result metadata
                self.state.driver_json = text.decode()
            data = ros2.encode_log(t_ns, json.loads(text)["kind"], text.decode())
            self.seg.mcap.add_message(
                self.seg.channels[EVENTS_TOPIC],
                log_time=t_ns,
                data=data,
                publish_time=t_ns,
                sequence=cyc & 0xFFFFFFFF,
            )
            written.append((t_ns, data))
        self.state.events += len(evs)
        if urgent:
            self.flush()
        return written

    def write_frames(self, frames: np.ndarray) -> None:
        """Classic frames in bulk as ``can_msgs/msg/Frame``, FD frames one by one as ``FdFrame``."""
        fd = frames["is_fd"] != 0
        classic = frames[~fd]
        payloads = iter(ros2.can_frame_layout().encode_many(len(classic), ros2.can_frame_columns(classic)))
        add, chs = self.seg.append.add, self.seg.channels
        for seq, (frame, is_fd) in enumerate(zip(frames, fd.tolist()), self.state.frames):
            t_ns = int(frame["t_ns"])
            if is_fd:
                ch, data = chs[CAN_FD_TOPIC], ros2.encode_fd_frame(frame)
            else:
                ch, data = chs[CAN_TOPIC], next(payloads)
            add(ch, t_ns, data, t_ns, seq & 0xFFFFFFFF)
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


def _final_metadata(
    reason: str, state: _State, cycles: ShmRing, events: ShmRing, frames: ShmRing | None
) -> dict[str, str]:
    """The ``hilctl.result`` record: how the recording ended and what it holds."""
    final = {
        "clean": "true" if reason == "finished" else "false",
        "reason": reason,
        "records_written": str(state.cycles),
        "records_dropped": str(cycles.dropped),
        "events_written": str(state.events),
        "events_dropped": str(events.dropped),
        "can_frames_written": str(state.frames),
        "can_frames_dropped": str(frames.dropped if frames is not None else 0),
        "segments": str(len(state.segments)),
    }
    if state.driver_json is not None:
        final["driver"] = state.driver_json
    return final


def rescue(spec: WriterSpec, path: Path, cycles: ShmRing, events: ShmRing, frames: ShmRing | None, why: str) -> int:
    """After the writer died: what the rings still hold, appended to ``path`` as one more MCAP.

    Runs in the control process (the rings' only reader now). The reader resynchronises onto the
    appended chunks past the dead writer's last flush; the records saved are returned. Raises
    ``OSError`` when the file cannot take them either (disk full).
    """
    sw = _SegmentWriter(spec, append_to=path)
    try:
        while True:
            batch, evs = cycles.pop_many(_BATCH), events.pop_many(_BATCH)
            fr = frames.pop_many(_BATCH) if frames is not None else batch[:0]
            if len(batch):
                sw.write_cycles(batch)
            if len(evs):
                sw.write_events(evs)
            if frames is not None and len(fr):
                sw.write_frames(fr)
            if not (len(batch) or len(evs) or (frames is not None and len(fr))):
                break
    finally:
        sw.finish(_final_metadata(f"{why}; the rest saved by the control process", sw.state, cycles, events, frames))
    return sw.state.cycles


def writer_main(spec: WriterSpec, in_process: bool = False) -> None:
    """Entry point of the writer process (or, ``in_process``, of a thread of the control process:
    no signal handlers, no nice, no parent watch; it stops when the rings ask it to)."""
    state_box: dict[str, Any] = {"sigterm": False, "orphaned": False}
    if not in_process:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

        def _on_term(signum: int, frame: object) -> None:
            state_box["sigterm"] = True

        def _on_orphaned(signum: int, frame: object) -> None:
            state_box["orphaned"] = True

        signal.signal(signal.SIGTERM, _on_term)
        # SIGUSR1, which nothing else sends (a hang-up of a nohup'd run must not stop the writer)
        signal.signal(signal.SIGUSR1, _on_orphaned)
        die_with_parent(spec.parent_pid, signal.SIGUSR1)  # the moment the control process dies, wherever we block
        if spec.options.writer_nice:
            with contextlib.suppress(OSError):
                os.nice(spec.options.writer_nice)
    cycles = ShmRing.attach(spec.cycle_ring, cycle_layout(spec.n_joints).dtype)
    events = ShmRing.attach(spec.event_ring, event_dtype(spec.event_json_max))
    frames = ShmRing.attach(spec.can_ring, can_dtype()) if spec.can_ring else None
    rings = [r for r in (cycles, events, frames) if r is not None]
    sw = _SegmentWriter(spec)
    live = open_live(spec.options.live, sw, spec.urdf) if spec.options.live.enabled else None
    cycles.mark_ready()
    reason = "finished"
    failed = False
    parent_died = False
    try:
        last_flush = time.monotonic()
        dirty = False
        while True:
            stopping = cycles.stop_requested or state_box["sigterm"]
            parent_died = not in_process and (state_box["orphaned"] or os.getppid() != spec.parent_pid)
            busy = False
            batch = cycles.pop_many(_BATCH)
            if len(batch):
                sw.write_cycles(batch)
                busy = len(batch) == _BATCH
                if live is not None:
                    live.publish_cycles(batch)
            evs = events.pop_many(_BATCH)
            if len(evs):
                written = sw.write_events(evs)
                if live is not None:
                    live.publish(EVENTS_TOPIC, written)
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
    except OSError as exc:  # disk full, I/O error: one line, not a traceback; the parent sees exit 1
        reason = f"writer error: {exc}"
        print(f"hilctl recorder: {exc}; stopping (what was flushed stays readable)", file=sys.stderr)
        failed = True
    except BaseException as exc:
        reason = f"writer error: {exc!r}"
        raise
    finally:
        final = _final_metadata(reason, sw.state, cycles, events, frames)
        if live is not None:
            live.close()
        try:
            sw.finish(final)
        except OSError:  # the summary section cannot be written either: the reader recovers the chunks
            failed = True
        for ring in rings:
            ring.close()
            if parent_died:
                ring.unlink()  # the creator cannot any more
    if failed:
        sys.exit(1)
