"""Fault injection in the virtual arm, set from the profile: what a real bench does to a link or a drive.

- ``frames``: drop, delay or corrupt frames, at a per-frame ``rate`` and/or inside a burst window,
  on the way in (host -> arm, ``rx``) or out (arm -> host, ``tx``), optionally for one node/kind.
- ``silent``: a drive stops transmitting (still runs its firmware: its watchdog still protects).
- ``stuck_encoder``: a drive keeps reporting the position it had when the fault started.
- ``drive_faults``: a drive raises an internal fault (EMCY overcurrent/overtemp) at a time.
- ``outliers``: single-sample position spikes at a rate.

Times are arm (simulated) seconds; one seeded generator drawn in a fixed order makes lock-step
runs deterministic.
"""

from __future__ import annotations

import heapq
import itertools
import math
from typing import Literal

import can
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hilctl_drivers.codec import (
    COMMAND_BASE,
    EMCY_BASE,
    ESTOP_ID,
    FEEDBACK_BASE,
    HEARTBEAT_BASE,
    POSITION_BASE,
    SESSION_BASE,
    STATUS_BASE,
    SYNC_ID,
    EmcyCode,
)

FrameKind = Literal["any", "sync", "command", "feedback", "emcy", "status", "heartbeat", "estop", "session", "position"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Window(_Model):
    """A time window; ``duration_s`` None means until the end of the run."""

    # when the fault starts (arm time)
    start_s: float = Field(0.0, ge=0)
    # how long it lasts; None: forever
    duration_s: float | None = Field(None, gt=0)

    def active(self, t_s: float) -> bool:
        return t_s >= self.start_s and (self.duration_s is None or t_s < self.start_s + self.duration_s)


class FrameFault(Window):
    """Drop, delay or corrupt matching frames, each with probability ``rate`` inside the window."""

    # what happens to a hit frame
    action: Literal["drop", "delay", "corrupt"]
    # rx: host -> arm frames; tx: arm -> host frames
    direction: Literal["rx", "tx"] = "rx"
    # which frames are exposed
    frame: FrameKind = "any"
    # only this node's frames (None: every node; SYNC/ESTOP have no node)
    node: int | None = Field(None, ge=1, le=7)
    # probability per matching frame; 1.0 inside a window is a burst
    rate: float = Field(1.0, ge=0, le=1)
    # extra latency of a delayed frame
    delay_s: float = Field(0.0, ge=0)

    @model_validator(mode="after")
    def _delay_needs_time(self) -> FrameFault:
        if self.action == "delay" and self.delay_s <= 0:
            raise ValueError("action 'delay' needs delay_s > 0")
        return self


class NodeWindow(Window):
    """A fault of one drive during a window."""

    # the drive's node id
    node: int = Field(ge=1, le=7)


class DriveFaultAt(_Model):
    """A drive-internal fault raised once."""

    # the drive's node id
    node: int = Field(ge=1, le=7)
    # when (arm time)
    at_s: float = Field(ge=0)
    # the EMCY code the drive reports
    code: Literal["overcurrent", "overtemp"] = "overcurrent"


class Outliers(NodeWindow):
    """Position spikes: with probability ``rate`` per sample, add +-``magnitude_rad``."""

    # probability per feedback sample
    rate: float = Field(0.01, gt=0, le=1)
    # size of a spike
    magnitude_rad: float = Field(0.1, gt=0)


class FaultConfig(_Model):
    """Every fault to inject into one virtual arm run (all empty: a healthy arm)."""

    # frame-level link faults
    frames: tuple[FrameFault, ...] = ()
    # drives that stop transmitting
    silent: tuple[NodeWindow, ...] = ()
    # drives whose encoder freezes
    stuck_encoder: tuple[NodeWindow, ...] = ()
    # drive-internal faults (EMCY)
    drive_faults: tuple[DriveFaultAt, ...] = ()
    # sensor outliers
    outliers: tuple[Outliers, ...] = ()


def frame_kind(arbitration_id: int) -> tuple[str, int | None]:
    """The protocol kind and node of an id (``("unknown", None)`` outside the table)."""
    if arbitration_id == ESTOP_ID:
        return "estop", None
    if arbitration_id == SYNC_ID:
        return "sync", None
    for base, kind in (
        (HEARTBEAT_BASE, "heartbeat"),
        (POSITION_BASE, "position"),
        (SESSION_BASE, "session"),
        (STATUS_BASE, "status"),
        (COMMAND_BASE, "command"),
        (FEEDBACK_BASE, "feedback"),
        (EMCY_BASE, "emcy"),
    ):
        if base < arbitration_id <= base + 7:
            return kind, arbitration_id - base
    return "unknown", None


class FaultInjector:
    """Applies a ``FaultConfig``; the virtual arm passes every frame and sample through it.

    The ``touches_*`` flags and ``next_drive_fault_s`` say which hooks can change anything, so the
    arm skips the others: a healthy arm pays nothing per frame or step for faults it does not have.
    """

    def __init__(self, config: FaultConfig, seed: int) -> None:
        self.config = config
        self._frames = {d: tuple(f for f in config.frames if f.direction == d) for d in ("rx", "tx")}
        #: a frame host -> arm can be dropped, delayed or corrupted
        self.touches_rx = bool(self._frames["rx"])
        #: a frame arm -> host can be dropped, delayed, corrupted or silenced
        self.touches_tx = bool(self._frames["tx"]) or bool(config.silent)
        #: a reported position can be frozen or spiked
        self.touches_position = bool(config.stuck_encoder) or bool(config.outliers)
        self._rng = np.random.default_rng(seed)
        self._delayed: dict[str, list[tuple[float, int, can.Message]]] = {"rx": [], "tx": []}
        self._order = itertools.count()
        self._stuck: dict[int, float] = {}
        self._fired: set[int] = set()
        self.next_drive_fault_s = min((f.at_s for f in config.drive_faults), default=math.inf)
        self.counts: dict[str, int] = {"drop": 0, "delay": 0, "corrupt": 0, "outlier": 0}

    def filter(self, msg: can.Message, direction: str, t_s: float) -> can.Message | None:
        """The frame as it passes now (maybe corrupted), or None if dropped or held back."""
        kind, node = frame_kind(msg.arbitration_id)
        for f in self._frames[direction]:
            if not f.active(t_s):
                continue
            if (f.frame != "any" and f.frame != kind) or (f.node is not None and f.node != node):
                continue
            if f.rate < 1.0 and self._rng.random() >= f.rate:
                continue
            self.counts[f.action] += 1
            if f.action == "drop":
                return None
            if f.action == "delay":
                heapq.heappush(self._delayed[direction], (t_s + f.delay_s, next(self._order), msg))
                return None
            msg = self._corrupt(msg)
        return msg

    def _corrupt(self, msg: can.Message) -> can.Message:
        data = bytearray(msg.data)
        if data:
            bit = int(self._rng.integers(len(data) * 8))
            data[bit // 8] ^= 1 << (bit % 8)
        return can.Message(
            arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False, timestamp=msg.timestamp
        )

    def due(self, direction: str, t_s: float) -> list[can.Message]:
        """Delayed frames of ``direction`` whose time has come, oldest first."""
        heap = self._delayed[direction]
        out: list[can.Message] = []
        while heap and heap[0][0] <= t_s:
            out.append(heapq.heappop(heap)[2])
        return out

    def silent(self, node: int, t_s: float) -> bool:
        return any(w.node == node and w.active(t_s) for w in self.config.silent)

    def position(self, node: int, t_s: float, q_rad: float) -> float:
        """The position the encoder reports: stuck value, an outlier, or the input."""
        stuck = any(w.node == node and w.active(t_s) for w in self.config.stuck_encoder)
        if stuck:
            q_rad = self._stuck.setdefault(node, q_rad)
        else:
            self._stuck.pop(node, None)
        for o in self.config.outliers:
            if o.node == node and o.active(t_s) and self._rng.random() < o.rate:
                self.counts["outlier"] += 1
                q_rad += o.magnitude_rad if self._rng.random() < 0.5 else -o.magnitude_rad
        return q_rad

    def drive_faults_due(self, t_s: float) -> list[tuple[int, EmcyCode]]:
        """Drive faults whose time has come (each fires once); ``next_drive_fault_s`` says when the
        next one is due, so callers need not ask before."""
        out = []
        for i, f in enumerate(self.config.drive_faults):
            if i not in self._fired and t_s >= f.at_s:
                self._fired.add(i)
                out.append((f.node, EmcyCode[f.code.upper()]))
        pending = [f.at_s for i, f in enumerate(self.config.drive_faults) if i not in self._fired]
        self.next_drive_fault_s = min(pending, default=math.inf)
        return out
