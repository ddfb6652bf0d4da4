"""A link kind that is not CAN, as a plugin would write it: an arm behind a UDP API, in one module.

``link: {kind: udp-arm, port: N}`` reaches an arm that answers datagrams on 127.0.0.1 (the test's
``UdpArm``). Everything hilctl needs of the kind is here and registers itself: the options model,
the backend (``UdpArmLink``) with its own driver (``UdpArmDriver``: no CAN, no joint protocol) and
no wire, so ``validate`` judges no bus load. It reaches hilctl through the ``hilctl.link``
entry-point group (a test writes the entry point) and no existing module names it.

Datagrams (little endian): the host sends ``E`` (enable), ``D`` (disable), ``X`` (estop), ``T`` +
one float64 torque per joint, or ``S`` + u8 seq (sample now); the arm answers ``S`` with u8 seq,
then per joint u8 state, float64 q, qdot and applied torque.
"""

from __future__ import annotations

import socket
import struct
import time
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, field_validator

from hilctl_drivers.base import ArmDriver, DriveState, JointSample
from hilctl_drivers.link import ArmLink, BusWrap, LinkContext, LinkKind, LinkOptions, Supervision, register_link
from hilctl_drivers.supervision import CommLoss

if TYPE_CHECKING:
    from hilctl.config.profile import Profile

JOINT = struct.Struct("<Bddd")
ENABLE_TIMEOUT_S = 1.0


class UdpArmLinkConfig(LinkOptions):
    """An arm that answers a UDP API on the loopback interface."""

    kind: Literal["udp-arm"]
    # the arm's address: loopback only (a remote arm is a deliberate, reviewed change)
    host: str = "127.0.0.1"
    # the arm's UDP port
    port: int = Field(ge=1, le=65535)

    @field_validator("host")
    @classmethod
    def _loopback(cls, v: str) -> str:
        if v not in ("127.0.0.1", "::1", "localhost"):
            raise ValueError(f"{v!r} is not loopback")
        return v


def reply_size(n: int) -> int:
    return 2 + n * JOINT.size


class UdpArmDriver(ArmDriver):
    """The ``ArmDriver`` contract over the UDP API: one ``S`` datagram per sample, one ``T`` per command."""

    def __init__(self, options: UdpArmLinkConfig, supervision: Supervision) -> None:
        super().__init__(supervision.joints, feedback_timeout_s=supervision.feedback_timeout_s)
        self._addr = (options.host, options.port)
        self._missing_limit = supervision.missing_limit
        self._sock: socket.socket | None = None
        n = len(supervision.joints)
        self._n = n
        self._seq = 0
        self._missed = 0
        self._sample = JointSample(
            0, 0, np.zeros(n), np.zeros(n), np.zeros(n), (DriveState.DISABLED,) * n, np.zeros(n, dtype=bool)
        )

    def _send(self, data: bytes) -> None:
        assert self._sock is not None
        self._sock.send(data)

    def _open(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.connect(self._addr)

    def _enable(self) -> None:
        self._send(b"E")
        deadline = time.monotonic() + ENABLE_TIMEOUT_S
        while time.monotonic() < deadline:
            self._sync()
            if all(s is DriveState.ENABLED for s in self._collect(0.05).states):
                return
        raise TimeoutError(f"the UDP arm at {self._addr} did not enable within {ENABLE_TIMEOUT_S:g} s")

    def _sync(self) -> None:
        self._seq = (self._seq + 1) & 0xFF
        self._send(b"S" + bytes([self._seq]))

    def _collect(self, timeout_s: float) -> JointSample:
        assert self._sock is not None
        s = self._sample
        s.events = []
        s.fresh[:] = False
        s.t_ns = time.monotonic_ns()
        self._sock.settimeout(timeout_s)
        try:
            while True:
                data = self._sock.recv(256)
                if len(data) == reply_size(self._n) and data[0:1] == b"S" and data[1] == self._seq:
                    break
        except TimeoutError:
            self._missed += 1
            if self._missed == self._missing_limit:
                s.events.append(CommLoss(0, self._missed, s.t_ns))
            return s
        self._missed = 0
        states = []
        for i in range(self._n):
            state, q, qd, tau = JOINT.unpack_from(data, 2 + i * JOINT.size)
            states.append(DriveState(state))
            s.q_rad[i], s.qdot_rad_s[i], s.tau_nm[i] = q, qd, tau
        s.states, s.seq = tuple(states), self._seq
        s.fresh[:] = True
        return s

    def _write(self, tau_nm: list[float]) -> None:
        self._send(b"T" + struct.pack(f"<{self._n}d", *tau_nm))

    def _disable(self) -> None:
        self._send(b"D")

    def _estop(self, reason: int) -> None:
        self._send(b"X")

    def _close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class UdpArmLink(ArmLink):
    """The UDP arm: nothing to open but the driver's socket, the monotonic clock, no CAN bus."""

    def __init__(self, options: UdpArmLinkConfig) -> None:
        super().__init__()
        self.options = options

    @classmethod
    def open(cls, profile: Profile, context: LinkContext) -> UdpArmLink:
        options = profile.link
        assert isinstance(options, UdpArmLinkConfig)
        return cls(options)

    def driver(self, supervision: Supervision, wrap_bus: BusWrap | None = None) -> UdpArmDriver:
        return UdpArmDriver(self.options, supervision)

    def info(self) -> dict[str, object]:
        return {"udp_arm": f"{self.options.host}:{self.options.port}"}

    def _close(self) -> None:
        """The driver owns the socket; nothing else to release."""


register_link(LinkKind(options=UdpArmLinkConfig, backend="tests.drivers.udp_link:UdpArmLink"))
