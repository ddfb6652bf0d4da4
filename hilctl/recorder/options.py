"""Recorder parameters (the ``recorder`` section of a profile) and the event vocabulary."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from hilctl.bounds import FiniteFloat

#: kinds of events (``/rosout`` messages) (``Recorder.event`` rejects anything else)
EVENT_KINDS = ("state", "watchdog", "fault", "link", "info", "driver")

#: bytes available for one event's JSON text in the event ring
EVENT_JSON_MAX = 4064


class LiveOptions(BaseModel):
    """A Foxglove WebSocket live view served by the writer process (``hilctl run --live``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # serve the live view; needs the extra 'live' (foxglove-sdk)
    enabled: bool = False
    # the address it binds: loopback unless the profile explicitly opens it to a network
    host: str = Field("127.0.0.1", min_length=1, max_length=253)
    # TCP port (0 = any free port, printed at start)
    port: int = Field(8765, ge=0, le=65535)
    # cycles per second sent to clients (of log time): what a browser's plots can take
    rate_hz: FiniteFloat = Field(50.0, gt=0.0, le=1000.0)
    # messages queued per client before its oldest are dropped: a slow client loses data, never the run
    client_backlog: int = Field(256, ge=8, le=65536)


class RecorderOptions(BaseModel):
    """How a run is recorded to MCAP."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # default folder for logs when the CLI gives no --out
    out_dir: Path = Path("logs")
    # also record every raw CAN frame on /hil/can (about 4 frames per cycle for 2 joints)
    can: bool = False
    # uncompressed bytes gathered before a zstd chunk is closed: 64 KiB (about 68 cycles of 2
    # joints) is within 1 % of 1 MiB's file size, and a flipped bit costs one chunk
    # (bench/bench_recorder.py --chunks: 68 of 20000 cycles, against 1084 with 1 MiB)
    chunk_size_bytes: int = Field(64 * 1024, ge=4096, le=64 * 1024 * 1024)
    # a chunk is closed and the file flushed at least this often: a killed writer loses at most this
    flush_interval_s: FiniteFloat = Field(0.1, gt=0.0, le=10.0)
    # start a new segment file after this much log time (None = no time-based rotation)
    segment_max_s: FiniteFloat | None = Field(None, gt=0.0)
    # start a new segment once the file reaches this size, checked as chunks close (None = off)
    segment_max_bytes: int | None = Field(None, ge=64 * 1024)
    # cycle records the shared-memory ring holds while the writer catches up (16 s at 1 kHz)
    ring_capacity: int = Field(16384, ge=16, le=4_194_304)
    # events the event ring holds
    event_capacity: int = Field(1024, ge=16, le=65536)
    # raw CAN frames the CAN ring holds (only allocated with can: true)
    can_capacity: int = Field(65536, ge=16, le=4_194_304)
    # niceness added to the writer process so it yields the CPU to the control loop
    writer_nice: int = Field(5, ge=0, le=19)
    # how long start() waits for the writer process to open its file
    start_timeout_s: FiniteFloat = Field(60.0, gt=0.0, le=3600.0)
    # how long finish() waits for the writer to drain and close before terminating it
    finish_timeout_s: FiniteFloat = Field(60.0, gt=0.0, le=3600.0)
    # the live view (off by default)
    live: LiveOptions = LiveOptions()
    # where the writer runs: its own process (a deployment: it keeps writing on the other core), or a
    # thread of the control process (lock-step campaign points: no interpreter to start per point)
    writer: Literal["process", "thread"] = "process"

    @model_validator(mode="after")
    def _flush_before_rotation(self) -> RecorderOptions:
        if self.segment_max_s is not None and self.segment_max_s < self.flush_interval_s:
            raise ValueError(
                f"segment_max_s ({self.segment_max_s}) must be >= flush_interval_s ({self.flush_interval_s})"
            )
        if self.segment_max_bytes is not None and self.segment_max_bytes < self.chunk_size_bytes:
            raise ValueError(
                f"segment_max_bytes ({self.segment_max_bytes}) must be >= chunk_size_bytes "
                f"({self.chunk_size_bytes}): a segment is cut between chunks"
            )
        return self

    @property
    def rotating(self) -> bool:
        """True when the run is split into numbered segment files."""
        return self.segment_max_s is not None or self.segment_max_bytes is not None
