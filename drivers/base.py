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
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hilctl.exceptions import DriverStateError


class DriveState(enum.IntEnum):
    """Drive state machine, as encoded in the FEEDBACK and HEARTBEAT frames (4 bits)."""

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
    arrive for this SYNC (its values are then the last ones received).
    """

    t_ns: int
    seq: int
    q_rad: NDArray[np.float64]
    qdot_rad_s: NDArray[np.float64]
    tau_nm: NDArray[np.float64]
    states: tuple[DriveState, ...]
    fresh: NDArray[np.bool_]
    events: list[object] = field(default_factory=list)


class ArmDriver(ABC):
    """Base of every arm driver; public methods own the state checks, backends override ``_hooks``."""

    def __init__(self, joints: tuple[JointInfo, ...]) -> None:
        if not joints:
            raise ValueError("an arm needs at least one joint")
        self._joints = joints
        self._state = DriverState.CLOSED

    @property
    def joints(self) -> tuple[JointInfo, ...]:
        return self._joints

    @property
    def state(self) -> DriverState:
        return self._state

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

    def read(self, while_waiting: Callable[[], None] | None = None) -> JointSample:
        """Trigger one SYNC and collect every joint's feedback (realtime: should be fast).

        ``while_waiting`` runs once the SYNC is out, while the feedback is in flight: the bus round
        trip is otherwise idle time of the loop (the daemon integrates its controller there).
        """
        self._require(DriverState.INACTIVE, DriverState.ACTIVE, DriverState.FAULT)
        return self._read(while_waiting)

    def write(self, tau_nm: NDArray[np.float64]) -> None:
        """Send one torque command per joint, latched by the drives on the next SYNC (realtime)."""
        self._require(DriverState.ACTIVE)
        self._write(tau_nm)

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

    def __enter__(self) -> "ArmDriver":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _enable(self) -> None: ...

    @abstractmethod
    def _read(self, while_waiting: Callable[[], None] | None) -> JointSample: ...

    @abstractmethod
    def _write(self, tau_nm: NDArray[np.float64]) -> None: ...

    @abstractmethod
    def _disable(self) -> None: ...

    @abstractmethod
    def _estop(self, reason: int) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...
