"""The control-process side of the recorder: non-blocking hand-off of cycles, events and frames.

Phases (a state contract): constructed -> ``spawn()`` (rings allocated, writer process started: from
here ``record`` / ``event`` / ``can_frame`` queue, the writer drains them once its file is open) ->
``wait_ready()`` (returns once the writer has opened its file; raises ``RecorderError`` if it exited
or timed out) -> the control loop's ``record`` / ``event`` / ``can_frame`` (never block; full rings
drop and count) -> ``finish()`` (writer drains, writes the final counts, closes; idempotent; also
safe after a failed ``spawn``/``wait_ready`` or with no ``wait_ready`` at all). ``start()`` is
``spawn()`` then ``wait_ready()``; a daemon spawns first and builds its link and controller while
the writer's interpreter starts. ``record`` is part of the realtime loop; the other phases are not.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import re
import socket
import sys
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

import hilctl
from hilctl.exceptions import RecorderError
from hilctl.recorder.clock import EpochClock
from hilctl.recorder.options import EVENT_JSON_MAX, EVENT_KINDS, RecorderOptions
from hilctl.recorder.record import CAN_DATA_MAX, can_dtype, cycle_dtype, record_buffer
from hilctl.recorder.ring import ShmRing
from hilctl.recorder.writer import WriterSpec, event_dtype, rescue, segment_path, writer_main

_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
#: keys the recorder itself writes into the "hilctl" metadata record
RESERVED_METADATA = (
    "version",
    "deployment_id",
    "n_joints",
    "hostname",
    "platform",
    "python",
    "pid",
    "cpu_count",
    "started_at",
    "clock_anchor_epoch_ns",
    "clock_anchor_monotonic_ns",
    "segment",
)


#: how long a lock-step producer sleeps while a writer thread drains a full ring (it holds the GIL otherwise)
_WRITER_THREAD_YIELD_S = 0.0005


class _WriterThread(threading.Thread):
    """The writer in a thread of this process, with the part of a Process the recorder uses."""

    def __init__(self, spec: WriterSpec) -> None:
        super().__init__(name=f"hilctl-recorder-{spec.deployment_id}", daemon=True)
        self._spec = spec
        self.exitcode: int | None = None

    def run(self) -> None:
        try:
            writer_main(self._spec, in_process=True)
            self.exitcode = 0
        except SystemExit as exc:  # the writer's own "exit 1" on a write error
            self.exitcode = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            self.exitcode = 1
            raise

    def terminate(self) -> None:
        """Nothing to signal: the writer stops at the rings' stop request (``finish``)."""


@dataclass(frozen=True)
class RecorderResult:
    """What a finished recording produced."""

    paths: list[Path]
    records_written: int
    records_dropped: int
    events_written: int = 0
    events_dropped: int = 0
    can_frames_written: int = 0
    can_frames_dropped: int = 0


def _jsonable(value: Any) -> Any:
    """Event fields -> strict JSON values (numpy to Python, non-finite floats to null)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


class Recorder:
    """Records one deployment into ``<out_dir>/<deployment_id>.mcap`` (or numbered segments)."""

    def __init__(
        self,
        out_dir: Path,
        deployment_id: str,
        n_joints: int,
        *,
        metadata: dict[str, str],
        profile_yaml: str,
        options: RecorderOptions | None = None,
        clock: EpochClock | None = None,
        urdf: str = "",
    ) -> None:
        if not _ID_RE.match(deployment_id):
            raise ValueError(
                f"deployment_id {deployment_id!r}: use letters, digits, '.', '_' or '-' (it names the log file)"
            )
        for key, value in metadata.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise TypeError(f"metadata[{key!r}]: keys and values must be str, got {type(value).__name__}")
            if key in RESERVED_METADATA:
                raise ValueError(f"metadata[{key!r}]: reserved for the recorder")
        self.options = options or RecorderOptions()
        self.out_dir = Path(out_dir)
        self.deployment_id = deployment_id
        self.n_joints = n_joints
        self.dtype = cycle_dtype(n_joints)
        self.clock = clock or EpochClock()
        self._metadata = dict(metadata)
        self._profile_yaml = profile_yaml
        self._urdf = urdf  # the arm's URDF for the log ("" = none)
        self._cycles: ShmRing | None = None
        self._events: ShmRing | None = None
        self._frames: ShmRing | None = None
        self._proc: multiprocessing.process.BaseProcess | _WriterThread | None = None
        self._spec: WriterSpec | None = None
        self._spawned_at = 0.0
        self._result: RecorderResult | None = None
        self._ev_buf = np.zeros((), event_dtype(EVENT_JSON_MAX))
        self._can_buf = np.zeros((), can_dtype())

    # ---- non-realtime phases -------------------------------------------------------------
    @property
    def log_path(self) -> Path:
        """The run's (first) MCAP file."""
        return segment_path(self.out_dir, self.deployment_id, 1, self.options.rotating)

    @property
    def can_enabled(self) -> bool:
        return self.options.can

    def record_buffer(self) -> np.ndarray:
        """A reusable 0-d record of this recorder's dtype (see ``record.record_buffer``)."""
        return record_buffer(self.n_joints)

    def _run_metadata(self) -> dict[str, str]:
        meta = {
            "version": hilctl.__version__,
            "deployment_id": self.deployment_id,
            "n_joints": str(self.n_joints),
            "hostname": socket.gethostname(),
            "platform": platform.platform(),
            "python": sys.version.split()[0],
            "pid": str(os.getpid()),
            "cpu_count": str(os.cpu_count() or 0),
            "started_at": datetime.now(UTC).isoformat(),
            "clock_anchor_epoch_ns": str(self.clock.anchor_epoch_ns),
            "clock_anchor_monotonic_ns": str(self.clock.anchor_monotonic_ns),
        }
        meta.update(self._metadata)
        return meta

    def start(self) -> None:
        """Allocate the rings and spawn the writer; returns once the writer has opened its file."""
        self.spawn()
        self.wait_ready()

    def spawn(self) -> None:
        """Allocate the rings and start the writer process; returns without waiting for it."""
        if self._proc is not None or self._result is not None:
            raise RecorderError("Recorder.start() or spawn() called twice")
        self.out_dir.mkdir(parents=True, exist_ok=True)
        opts = self.options
        try:
            self._cycles = ShmRing.create(self.dtype, opts.ring_capacity)
            self._events = ShmRing.create(self._ev_buf.dtype, opts.event_capacity)
            if opts.can:
                self._frames = ShmRing.create(self._can_buf.dtype, opts.can_capacity)
            spec = WriterSpec(
                out_dir=self.out_dir,
                deployment_id=self.deployment_id,
                n_joints=self.n_joints,
                metadata=self._run_metadata(),
                profile_yaml=self._profile_yaml,
                options=opts,
                parent_pid=os.getpid(),
                cycle_ring=self._cycles.name,
                event_ring=self._events.name,
                event_json_max=EVENT_JSON_MAX,
                can_ring=self._frames.name if self._frames is not None else None,
                start_ns=self.clock.now_ns(),
                urdf=self._urdf,
            )
            self._spec = spec
            if opts.writer == "thread":
                self._proc = _WriterThread(spec)
            else:
                # spawn: a fresh interpreter, safe from a parent that runs threads (Zenoh, rich)
                ctx = multiprocessing.get_context("spawn")
                self._proc = ctx.Process(
                    target=writer_main,
                    args=(spec,),
                    name=f"hilctl-recorder-{self.deployment_id}",
                    daemon=True,
                )
            self._proc.start()
            self._spawned_at = time.monotonic()
        except BaseException:
            self._abort()
            raise

    def wait_ready(self) -> None:
        """Block until the writer has opened its file (``start_timeout_s`` from ``spawn``).

        On a writer that exited or timed out: stops it, releases the rings, raises ``RecorderError``.
        """
        proc, cycles = self._proc, self._cycles
        if proc is None or cycles is None:
            raise RecorderError("Recorder.wait_ready() before spawn()")
        if self._result is not None:
            raise RecorderError("Recorder.wait_ready() after finish()")
        timeout_s = self.options.start_timeout_s
        try:
            while not cycles.ready:
                if not proc.is_alive():
                    raise RecorderError(
                        f"recorder writer exited with code {proc.exitcode} before opening {self.log_path}"
                    )
                if time.monotonic() > self._spawned_at + timeout_s:
                    raise RecorderError(f"recorder writer not ready after {timeout_s} s")
                time.sleep(0.005)
        except BaseException:
            self._abort()
            raise

    def _abort(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5.0)
        self._release_rings()
        self._result = RecorderResult([], 0, 0)

    def _release_rings(self) -> None:
        for ring in (self._cycles, self._events, self._frames):
            if ring is not None:
                ring.close()
                ring.unlink()

    def alive(self) -> bool:
        """True while the writer process runs (check it off the hot path)."""
        return self._proc is not None and self._proc.is_alive()

    def finish(self) -> RecorderResult:
        """Drain, write the final counts, close the file(s); idempotent."""
        if self._result is not None:
            return self._result
        if self._proc is None or self._cycles is None or self._events is None:
            self._result = RecorderResult([], 0, 0)
            return self._result
        rings = [r for r in (self._cycles, self._events, self._frames) if r is not None]
        for ring in rings:
            ring.request_stop()
        self._proc.join(self.options.finish_timeout_s)
        if self._proc.is_alive():
            self._proc.terminate()  # SIGTERM: the writer still finalises what it has
            self._proc.join(10.0)
        exitcode = self._proc.exitcode
        frames = self._frames
        rescue_failure = self._rescue(exitcode) if exitcode != 0 else ""
        result = RecorderResult(
            paths=self._paths(),
            records_written=self._cycles.popped,
            records_dropped=self._cycles.dropped,
            events_written=self._events.popped,
            events_dropped=self._events.dropped,
            can_frames_written=frames.popped if frames is not None else 0,
            can_frames_dropped=frames.dropped if frames is not None else 0,
        )
        self._release_rings()
        self._result = result
        if exitcode != 0:
            raise RecorderError(f"recorder writer exited with code {exitcode}; log may be truncated{rescue_failure}")
        return result

    def _rescue(self, exitcode: int | None) -> str:
        """The writer died: append what the rings still hold to the log ourselves; "" or why not."""
        paths = self._paths()
        cycles, events, spec = self._cycles, self._events, self._spec
        if not paths or cycles is None or events is None or spec is None:
            return ""
        if not any(len(r) for r in (cycles, events, self._frames) if r is not None):
            return ""
        try:
            rescue(spec, paths[-1], cycles, events, self._frames, f"writer exited with code {exitcode}")
        except OSError as exc:
            return f"; the records it left could not be saved either: {exc}"
        return ""

    def _paths(self) -> list[Path]:
        if not self.options.rotating:
            return [self.log_path] if self.log_path.exists() else []
        return sorted(self.out_dir.glob(f"{self.deployment_id}-[0-9][0-9][0-9].mcap"))

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    # ---- realtime side: never blocks -------------------------------------------------------
    def record(self, rec: np.ndarray | np.void) -> bool:
        """Hand one cycle record to the writer; False when the ring was full (dropped, counted)
        or the recorder has already finished (or failed to start)."""
        if self._result is not None:
            return False
        ring = self._cycles
        if ring is None:
            raise RecorderError("Recorder.record() before start()")
        if isinstance(self._proc, _WriterThread):  # simulated time: wait for the writer, lose nothing
            while ring.full and self._proc.is_alive():
                time.sleep(_WRITER_THREAD_YIELD_S)
        return ring.push(rec)

    def event(self, kind: str, *, t_ns: int | None = None, cycle: int | None = None, **fields: Any) -> bool:
        """Queue one event (a ``/rosout`` message); ``t_ns``/``cycle`` default to now / the last record.

        False when the ring is full or the recorder has finished: a fault path may always call it.
        """
        if kind not in EVENT_KINDS:
            raise ValueError(f"event kind {kind!r}: expected one of {', '.join(EVENT_KINDS)}")
        if self._result is not None:
            return False
        ring = self._events
        if ring is None or self._cycles is None:
            raise RecorderError("Recorder.event() before start()")
        if t_ns is None:
            t_ns = self.clock.now_ns()
        if cycle is None:
            last = self._cycles.last
            cycle = int(last["cycle"]) if last is not None else 0
        text = json.dumps(
            {"t_ns": int(t_ns), "cycle": int(cycle), "kind": kind, **_jsonable(fields)},
            allow_nan=False,
            separators=(",", ":"),
        ).encode()
        if len(text) > EVENT_JSON_MAX:
            raise ValueError(f"event {kind!r} is {len(text)} bytes of JSON; limit {EVENT_JSON_MAX}")
        buf = self._ev_buf
        buf["t_ns"], buf["cycle"], buf["json"] = t_ns, cycle, text
        return ring.push(buf)

    def can_frame(
        self,
        t_ns: int,
        arbitration_id: int,
        data: bytes,
        *,
        rx: bool = True,
        is_extended: bool = False,
        is_fd: bool = False,
    ) -> bool:
        """Queue one raw CAN frame for ``/hil/can``; False when disabled or the ring was full."""
        ring = self._frames
        if ring is None or self._result is not None:
            return False
        n = len(data)
        if n > CAN_DATA_MAX:
            raise ValueError(f"CAN frame data is {n} bytes; at most {CAN_DATA_MAX}")
        buf = self._can_buf
        buf["t_ns"], buf["arbitration_id"], buf["length"] = t_ns, arbitration_id, n
        buf["is_rx"], buf["is_extended"], buf["is_fd"] = rx, is_extended, is_fd
        d = buf["data"]
        d[:n] = np.frombuffer(data, np.uint8)
        d[n:] = 0
        return ring.push(buf)
