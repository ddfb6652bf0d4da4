"""The driver contract the daemon talks to; it never learns whether MuJoCo or metal is behind it.

Lifecycle (ros2_control wording)::

    CLOSED --open()--> INACTIVE --enable()--> ACTIVE --disable()--> INACTIVE --close()--> CLOSED
                          any state --estop(reason)--> FAULT --disable()/close()--> ...

- CLOSED: nothing may be read or written.
- INACTIVE: the bus is open; ``read()`` works (drives report while disabled); ``write()`` is refused.
- ACTIVE: ``read()`` and ``write()`` are part of the realtime loop and must be fast.
- FAULT: ``write()`` is refused; the drives have been told to stop (ESTOP).
``close()`` is idempotent and safe after a partial ``open()``; it always leaves the drives disabled.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hilctl.exceptions import DriverStateError


class DriveState(enum.IntEnum):
    """Drive state machine, as encoded in the FEEDBACK (3 bits since protocol 2) and HEARTBEAT frames."""

    DISABLED = 0
    ENABLED = 1
    SAFE_HOLD = 2
    FAULT = 3
    TORQUE_OFF = 4


class DriverState(enum.Enum):
    """Host-side driver lifecycle state."""

    CLOSED = "closed"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"


#: the states in which the bus is open (``sync``/``collect`` allowed)
_OPEN = (DriverState.INACTIVE, DriverState.ACTIVE, DriverState.FAULT)


@dataclass(frozen=True)
class JointInfo:
    """One joint as the driver knows it (radians, Nm)."""

    name: str
    node_id: int
    torque_limit_nm: float
    position_min_rad: float
    position_max_rad: float


@dataclass
class JointSample:
    """One synchronous sample of every joint, taken at one SYNC.

    Arrays have one entry per joint. ``fresh`` is False for a joint whose feedback did not
    arrive for this SYNC (its values are then the last ones received). The sample ``collect()``
    returns is the driver's buffer, refilled by the next one (no allocation in the loop): ``copy()``
    it to keep it; ``read()`` returns a copy. ``heard`` is True for a joint that answered anything
    since the previous SYNC, late answers to an earlier SYNC included.
    """

    t_ns: int
    seq: int
    q_rad: NDArray[np.float64]
    qdot_rad_s: NDArray[np.float64]
    tau_nm: NDArray[np.float64]
    states: tuple[DriveState, ...]
    fresh: NDArray[np.bool_]
    events: list[object] = field(default_factory=list)
    heard: NDArray[np.bool_] | None = None  # None: the backend cannot tell (read fresh instead)

    def copy(self) -> JointSample:
        """A sample that owns its arrays."""
        return JointSample(
            self.t_ns,
            self.seq,
            self.q_rad.copy(),
            self.qdot_rad_s.copy(),
            self.tau_nm.copy(),
            self.states,
            self.fresh.copy(),
            list(self.events),
            None if self.heard is None else self.heard.copy(),
        )


@dataclass
class DriverCounters:
    """What the driver counted over its life; lands in the log's result metadata and ``analyze``."""

    syncs: int = 0
    commands: int = 0
    # joint-cycles whose feedback was not this SYNC's answer (late or missing)
    not_fresh_feedback: int = 0
    # commands whose torque the last line of defence changed (limit or non-finite)
    clamped_commands: int = 0
    non_finite_commands: int = 0


class ArmDriver(ABC):
    """Base of every arm driver; public methods own the state checks, the torque clamp on the wire's
    grid, the feedback timeout and the counters; backends override the ``_hooks`` only."""

    def __init__(
        self, joints: tuple[JointInfo, ...], *, feedback_timeout_s: float = 0.002, torque_lsb_nm: float | None = None
    ) -> None:
        if not joints:
            raise ValueError("an arm needs at least one joint")
        if not feedback_timeout_s > 0:
            raise ValueError(f"feedback_timeout_s must be > 0, got {feedback_timeout_s}")
        self._joints = joints
        self._state = DriverState.CLOSED
        self._timeout_s = feedback_timeout_s
        # limits on the wire's torque grid, rounded down: rounding can never encode more than tau_N
        self._limits = [
            math.floor(j.torque_limit_nm / torque_lsb_nm + 1e-9) * torque_lsb_nm if torque_lsb_nm else j.torque_limit_nm
            for j in joints
        ]
        self._tau_out = [0.0] * len(joints)
        self.counts = DriverCounters()

    @property
    def joints(self) -> tuple[JointInfo, ...]:
        return self._joints

    @property
    def state(self) -> DriverState:
        return self._state

    @property
    def last_command_nm(self) -> tuple[float, ...]:
        """The torques last written (after the clamp): what the drives hold until the next command."""
        return tuple(self._tau_out)

    @property
    def torque_limits_nm(self) -> tuple[float, ...]:
        """Each joint's clamp limit (on the wire's grid)."""
        return tuple(self._limits)

    def _require(self, *allowed: DriverState) -> None:
        if self._state not in allowed:
            names = ", ".join(s.value for s in allowed)
            raise DriverStateError(f"driver is {self._state.value}; this needs {names}")

    def open(self) -> None:
        """Open the bus and start listening (non-realtime)."""
        self._require(DriverState.CLOSED)
        self._open()
        self._state = DriverState.INACTIVE

    def enable(self) -> None:
        """Reset faults and enable every drive with zero torque (non-realtime)."""
        self._require(DriverState.INACTIVE)
        try:
            self._enable()
        except BaseException:
            self._state = DriverState.FAULT  # some drives may be enabled: close() must disable them
            raise
        self._state = DriverState.ACTIVE

    def sync(self) -> None:
        """Trigger one synchronous sample of every joint (realtime: should be fast).

        The drives answer while the host does other work: ``collect()`` then takes the answers.
        """
        if self._state not in _OPEN:
            self._require(*_OPEN)
        self.counts.syncs += 1
        self._sync()

    def collect(self) -> JointSample:
        """This SYNC's feedback, waiting at most the feedback timeout (realtime)."""
        if self._state not in _OPEN:
            self._require(*_OPEN)
        sample = self._collect(self._timeout_s)
        self.counts.not_fresh_feedback += sample.fresh.tolist().count(False)  # a third of np.count_nonzero's cost
        return sample

    def read(self) -> JointSample:
        """``sync()`` then ``collect()``: one sample of its own, for callers with nothing to overlap."""
        self.sync()
        return self.collect().copy()

    def write(self, tau_nm: Sequence[float] | NDArray[np.float64]) -> None:
        """Send one torque command per joint, latched by the drives on the next SYNC (realtime).

        Last line of defence: |tau| <= each joint's limit on the wire's grid, non-finite -> 0 (counted).
        """
        if self._state is not DriverState.ACTIVE:
            self._require(DriverState.ACTIVE)
        limits, out = self._limits, self._tau_out
        if len(tau_nm) != len(limits):
            raise ValueError(f"tau_nm needs {len(limits)} values, got {len(tau_nm)}")
        changed = False
        values = tau_nm.tolist() if isinstance(tau_nm, np.ndarray) else tau_nm  # floats: no numpy per element
        for i, lim in enumerate(limits):
            v = float(values[i])
            if -lim <= v <= lim:  # the hot path (NaN fails it too)
                pass
            elif v != v or v in (math.inf, -math.inf):
                self.counts.non_finite_commands += 1
                v, changed = 0.0, True
            elif v > lim:
                v, changed = lim, True
            elif v < -lim:
                v, changed = -lim, True
            out[i] = v
        if changed:
            self.counts.clamped_commands += 1
        self.counts.commands += 1
        self._write(out)

    def counters(self) -> dict[str, Any]:
        """The counters as JSON-ready values (backends add their own)."""
        return asdict(self.counts)

    def disable(self) -> None:
        """Command zero torque and disable every drive."""
        if self._state in (DriverState.ACTIVE, DriverState.FAULT):
            self._disable()
            self._state = DriverState.INACTIVE

    def estop(self, reason: int) -> None:
        """Broadcast ESTOP; allowed in every open state, idempotent."""
        if self._state is DriverState.CLOSED:
            return
        self._estop(reason)
        self._state = DriverState.FAULT

    def close(self) -> None:
        """Disable the drives and release the bus; idempotent and safe after a partial open."""
        if self._state is DriverState.CLOSED:
            return
        try:
            self.disable()
        finally:
            self._close()
            self._state = DriverState.CLOSED

    def __enter__(self) -> ArmDriver:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _enable(self) -> None: ...

    @abstractmethod
    def _sync(self) -> None: ...

    @abstractmethod
    def _collect(self, timeout_s: float) -> JointSample: ...

    @abstractmethod
    def _write(self, tau_nm: list[float]) -> None:
        """Send the clamped torques (a list reused every cycle: do not keep it)."""

    @abstractmethod
    def _disable(self) -> None: ...

    @abstractmethod
    def _estop(self, reason: int) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...
