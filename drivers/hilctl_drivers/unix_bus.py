"""``UnixCanBus``: a virtual CAN bus between processes on kernel datagram sockets (``AF_UNIX``).

Registered through the ``can.interface`` entry point as ``unix``, so ``can.Bus(interface="unix",
channel="/run/user/1000/hilctl-dep/can")`` works. It gives a virtual arm in another process a bus
with kernel latency (a datagram round trip between two Python processes takes tens of
microseconds; the Zenoh bus takes hundreds, through its runtime's threads).

- **The channel is a directory** only the deployment's user can enter: created ``0700`` when
  missing; an existing one must be a real directory of this uid that no one else can read or
  enter. Each member binds its own datagram socket there (``<pid>-<n>.sock``, named through the
  directory's descriptor, so a deep directory is no problem) and a send reaches every other
  member, as a frame on a CAN bus reaches every node (addressed by the directory's path where it
  fits a socket address: a lookup through ``/proc/self/fd`` costs a send 3 us here). Own frames
  are never heard.
- **Frames travel in SocketCAN's layout**: ``struct can_frame`` (16 bytes) or ``canfd_frame``
  (72 bytes), native byte order, so the bytes are what a kernel ``vcan`` would carry (packed
  with ``struct``: python-can's socketcan helpers cost 4 us a frame here, a third of a round
  trip). One datagram holds one or more whole frames of one kind (``send_batch`` sends a cycle's
  frames as one datagram, one write per peer); the first frame's ``CANFD_FDF`` flag tells the
  kind. A datagram of any other length is counted and dropped.
- **Sender credentials are checked** (``SO_PASSCRED``: the kernel attaches the sender's pid and
  uid to every datagram). A datagram from another uid, from an unbound socket, from a socket whose
  name does not carry the sender's pid (one process posing as another) or that is not in the
  channel directory, or from a pid not in ``members`` when that is given, is dropped,
  counted in ``foreign_dropped`` and kept for ``take_foreign()``: the CAN driver reports it as a
  foreign frame, which the ``foreign_commander`` check sees.
- **Receive blocks in the kernel** (``select`` with the timeout at microsecond resolution, then
  one non-blocking read): no sleep-and-poll loop. **Send never blocks**: when a peer's queue is
  full (the kernel holds ``net.unix.max_dgram_qlen`` datagrams, 10 by default) the frame is
  dropped for that peer and counted in ``overruns``, as a CAN controller overruns. Members are
  looked up every ``RESCAN_S`` (a member that joins is heard within it); a peer whose socket is
  gone is forgotten until the directory changes.
- **A raw path for a peer that works on frame rows** (the virtual arm's firmware kernels take
  ``struct can_frame`` rows): ``recv_rows`` receives one datagram of classic frames straight into
  the caller's buffer (``recvmsg_into``, no message objects) and ``send_rows`` sends a block of
  rows as one datagram, under the same credential checks, counters and non-blocking sends. A
  datagram of CAN FD frames is left for ``recv()``, as messages.
- **A port for a compiled reader** (``row_port``: the realtime arm reads, handles and answers a
  datagram in one compiled call, ``hilctl_sim.firmware.serve_rows``): the socket, the other
  members' addresses as raw ``sockaddr_un`` rows, and the senders already accepted as raw rows of
  their address and credentials' pid and uid. The reader takes a datagram without Python only
  when it comes whole (no ``msg_flags``) from a sender in that table; any other one it hands to
  ``admit_port_datagram``, which runs every check above on it (a refusal counted and kept, a cut
  datagram counted) and adds an accepted sender to the table. The table is emptied with the cache
  when the directory changes; the reader counts a full peer queue in ``io[IO_OVERRUNS]`` (part of
  ``overruns``) and marks a peer gone in ``io[IO_GONE]`` (forgotten at ``refresh_port``).
"""

from __future__ import annotations

import itertools
import os
import select
import socket
import stat
import struct
import sys
import time
from collections import deque
from collections.abc import Iterable, Sequence
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np
from can.interfaces.socketcan.constants import CAN_MAX_DLEN, CANFD_FDF, CANFD_MAX_DLEN, CANFD_MTU
from can.util import CAN_FD_DLC
from numpy.typing import NDArray

from hilctl_drivers.codec import DataFrame

__all__ = [
    "CLASSIC_FRAME",
    "ForeignDatagram",
    "RowPort",
    "UnixCanBus",
    "can_id",
    "pack",
    "port_error",
    "unpack",
    "unpack_classic",
]

#: largest datagram read at once: a batch of FD frames
MAX_DATAGRAM = 64 * CANFD_MTU
#: how often a sender looks for members that joined or left (a member that joins is heard this soon)
RESCAN_S = 0.02
#: foreign datagrams kept for ``take_foreign`` (the count goes on)
FOREIGN_KEPT = 64

_CRED = struct.Struct("=iII")  # struct ucred: pid, uid, gid
_SCM_CRED = (socket.SOL_SOCKET, socket.SCM_CREDENTIALS)
_NO_CRED = (-1, -1, b"")
_SUN_PATH = 108  # bytes of sockaddr_un.sun_path, its terminating NUL included
_ANCILLARY = socket.CMSG_SPACE(_CRED.size)
_EFF, _RTR, _ERR = 0x80000000, 0x40000000, 0x20000000
_SFF_MASK = 0x7FF  # a can_id no greater: a standard-id data frame (no flag bits)
_BRS, _ESI = 0x01, 0x02
#: struct can_frame: can_id, len, __pad, __res0, len8_dlc, data[8]; struct canfd_frame: can_id,
#: len, flags, __res0, __res1, data[64] (native byte order, as the kernel hands them out)
CLASSIC_FRAME = struct.Struct(f"=IB3x{CAN_MAX_DLEN}s")
_FD_FRAME = struct.Struct(f"=IBB2x{CANFD_MAX_DLEN}s")
_FD_LENGTHS = tuple(CAN_FD_DLC)
_NUMBER = itertools.count()
_NONE: tuple[()] = ()
#: the row port's layout (``RowPort``): a raw ``sockaddr_un`` row (family, path, NUL), a trusted
#: sender's row (its address, then its credentials' pid and uid as the kernel lays them out), and
#: the ``io`` slots a compiled reader fills for ``admit_port_datagram`` or counts in
ADDR_BYTES = 112  # sizeof(struct sockaddr_un) is 110
TRUSTED_IDS = ADDR_BYTES  # the pid and uid bytes of a trusted row
TRUSTED_ROW = ADDR_BYTES + 8
TRUSTED_KEPT = 8  # trusted rows (a bus has a member or two; a full table only costs Python a check)
#: the row port's C layouts are LP64 little-endian Linux's
PORT_LAYOUT_HOLDS = sys.platform == "linux" and sys.byteorder == "little" and struct.calcsize("P") == 8
CONTROL_BYTES = _ANCILLARY  # SCM_CREDENTIALS and no more: the kernel installs no fds a sender passes
IO_SIZE, IO_NAMELEN, IO_CONTROLLEN, IO_FLAGS, IO_OVERRUNS, IO_GONE, IO_ERRNO = range(7)
IO_READER = 7  # io slots from here on are the reader's own
IO_WIDTH = 12
FD_FLAGS_BYTE = 5  # canfd_frame's flags byte (can_frame's __pad, always 0): CANFD_FDF marks FD frames
_AF_UNIX = struct.pack("=H", socket.AF_UNIX)
_CMSG_HDR = struct.Struct("=Qii")  # struct cmsghdr: cmsg_len (size_t), cmsg_level, cmsg_type


@dataclass(slots=True)
class RowPort:
    """What a compiled reader of the bus needs (see the module docstring): the socket's descriptor,
    scratch for a received sender's address and control data, the trusted senders' rows (a row's
    length 0: empty) and the other members' raw addresses, all refreshed by ``refresh_port``."""

    fd: int
    name: NDArray[np.uint8]
    control: NDArray[np.uint8]
    trusted: NDArray[np.uint8]
    trusted_len: NDArray[np.int64]
    peers: NDArray[np.uint8]
    peer_len: NDArray[np.int64]
    io: NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class ForeignDatagram:
    """A datagram the bus refused: who sent it (as the kernel says), why, and its first frame."""

    pid: int
    uid: int
    address: str
    reason: str
    arbitration_id: int
    data: bytes


def check_channel_dir(path: Path) -> None:
    """Create ``path`` 0700 if missing; refuse one that another user could enter or that is not ours."""
    try:
        path.mkdir(mode=0o700)
    except FileExistsError:
        pass
    except OSError as e:
        raise can.CanInitializationError(f"cannot create the bus directory {path}: {e.strerror}") from e
    st = path.lstat()
    if not stat.S_ISDIR(st.st_mode):
        raise can.CanInitializationError(f"the bus channel {path} is not a directory (a symlink is refused)")
    if st.st_uid != os.geteuid():
        raise can.CanInitializationError(f"the bus directory {path} belongs to uid {st.st_uid}, not {os.geteuid()}")
    if st.st_mode & 0o077:
        raise can.CanInitializationError(
            f"the bus directory {path} is mode {stat.S_IMODE(st.st_mode):o}: only its user may enter it (0700)"
        )


def _ancillary(control: bytes) -> list[tuple[int, int, bytes]]:
    """Control data as ``socket.recvmsg`` hands it out: ``(level, type, data)`` per message."""
    out, at = [], 0
    while at + _CMSG_HDR.size <= len(control):
        length, level, kind = _CMSG_HDR.unpack_from(control, at)
        if length < _CMSG_HDR.size:
            break
        out.append((level, kind, control[at + _CMSG_HDR.size : at + length]))
        at += (length + 7) & ~7
    return out


def _address(raw: bytes) -> str | bytes | None:
    """A sender's ``sockaddr_un`` as ``socket.recvmsg`` decodes it: None (no address), the abstract
    name as bytes, or the path as str."""
    if not raw:
        return None
    path = raw[len(_AF_UNIX) :]
    if path[:1] == b"\0":
        return path
    return os.fsdecode(path.split(b"\0", 1)[0])


def port_error(io: NDArray[np.int64]) -> OSError:
    """The error a compiled reader met (``io[IO_ERRNO]``), as Python raises it."""
    code = int(io[IO_ERRNO])
    return OSError(code, os.strerror(code))


def can_id(m: can.Message) -> int:
    """``struct can_frame``'s ``can_id`` of a message: its id and the EFF, RTR and ERR flag bits."""
    out = m.arbitration_id & 0x1FFFFFFF
    if m.is_extended_id:
        out |= _EFF
    if m.is_remote_frame:
        out |= _RTR
    if m.is_error_frame:
        out |= _ERR
    return out


def _frame_bytes(m: can.Message) -> bytes:
    """One frame in SocketCAN's layout (``len8_dlc`` stays 0: payloads here are real lengths)."""
    if m.is_fd:
        flags = CANFD_FDF | (_BRS if m.bitrate_switch else 0) | (_ESI if m.error_state_indicator else 0)
        data = bytes(m.data)
        return _FD_FRAME.pack(can_id(m), _fd_len(len(data)), flags, data)
    return CLASSIC_FRAME.pack(can_id(m), m.dlc, bytes(m.data))


def _fd_len(n: int) -> int:
    """The CAN FD length a payload of ``n`` bytes travels as (the next valid DLC length)."""
    return next(x for x in _FD_LENGTHS if x >= n)


def pack(msgs: Iterable[can.Message]) -> bytes:
    """Frames to one datagram, each in SocketCAN's layout (the protocol's own frames, ``DataFrame``:
    one ``struct`` call each, none of ``_frame_bytes``'s flag tests)."""
    classic = CLASSIC_FRAME.pack
    return b"".join(
        [classic(m.arbitration_id, m.dlc, m.data) if type(m) is DataFrame else _frame_bytes(m) for m in msgs]
    )


def unpack(datagram: bytes | memoryview, channel: str, timestamp: float) -> list[can.Message] | None:
    """One datagram back to frames; None when its length is no whole number of one kind of frame."""
    if not datagram:
        return None
    fd = bool(datagram[FD_FLAGS_BYTE] & CANFD_FDF)
    layout = _FD_FRAME if fd else CLASSIC_FRAME
    if len(datagram) % layout.size:
        return None
    if not fd:
        return unpack_classic(datagram, channel, timestamp)
    return _unpack_frames(datagram, fd, channel, timestamp)


def unpack_classic(datagram: bytes | memoryview, channel: str, timestamp: float) -> list[can.Message]:
    """Classic frames: a standard-id data frame (every frame of the protocol) as a ``DataFrame``,
    at a third of ``can.Message``'s keyword construction; any other kind through the full path
    (its pad bytes are not read: a set bit there is no FD flag)."""
    out: list[can.Message] = []
    for can_id, length, data in CLASSIC_FRAME.iter_unpack(datagram):
        if can_id > _SFF_MASK or length > CAN_MAX_DLEN:  # an extended, remote or error frame, or garbage
            out += _unpack_frames(CLASSIC_FRAME.pack(can_id, length, data), False, channel, timestamp)
            continue
        m = DataFrame(can_id, data[:length])
        m.timestamp, m.channel = timestamp, channel
        out.append(m)
    return out


def _unpack_frames(datagram: bytes | memoryview, fd: bool, channel: str, timestamp: float) -> list[can.Message]:
    """Frames of any kind (extended, remote, error, FD) as python-can builds them."""
    layout = _FD_FRAME if fd else CLASSIC_FRAME
    out = []
    for can_id, length, *rest in layout.iter_unpack(datagram):
        flags, data = (rest[0], rest[1]) if fd else (0, rest[0])
        extended = bool(can_id & _EFF)
        remote = bool(can_id & _RTR)
        n = min(length, CANFD_MAX_DLEN if fd else CAN_MAX_DLEN)
        out.append(
            can.Message(
                timestamp=timestamp,
                arbitration_id=can_id & (0x1FFFFFFF if extended else _SFF_MASK),
                is_extended_id=extended,
                is_remote_frame=remote,
                is_error_frame=bool(can_id & _ERR),
                is_fd=fd,
                bitrate_switch=bool(flags & _BRS),
                error_state_indicator=bool(flags & _ESI),
                dlc=n,
                data=None if remote else data[:n],
                channel=channel,
                is_rx=True,
                check=False,
            )
        )
    return out


class UnixCanBus(can.BusABC):
    """One member of a kernel-socket virtual CAN bus (see the module docstring).

    :param channel: the bus directory (created 0700 when missing).
    :param members: pids allowed to send; None: any process of this uid bound in the directory.
    """

    def __init__(self, channel: str, *, members: Sequence[int] | None = None, **kwargs: Any) -> None:
        self._dir = Path(channel).absolute()
        check_channel_dir(self._dir)
        self._pid, self._uid = os.getpid(), os.geteuid()
        self._name = f"{self._pid}-{next(_NUMBER)}.sock"
        self.socket_path = str(self._dir / self._name)
        # sockets are named through the directory's descriptor (/proc/self/fd/N/NAME): an AF_UNIX
        # path holds 107 bytes, a deployment's private directory may be deeper than that
        self._dir_fd = os.open(self._dir, os.O_PATH | os.O_DIRECTORY)
        self._via = f"/proc/self/fd/{self._dir_fd}/"
        self._path = self._via + self._name
        self._members = None if members is None else frozenset(members)
        self.channel_info = f"unix datagram CAN bus {self._dir} as {self._name}"
        self._sock: socket.socket | None = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            self._sock.bind(self._path)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
            self._sock.setblocking(False)
        except OSError as e:
            self._sock.close()
            self._sock = None
            os.close(self._dir_fd)
            raise can.CanInitializationError(f"cannot bind {self.socket_path}: {e.strerror}") from e
        self._fd = self._sock.fileno()
        self.channel = str(self._dir)
        self._peers: list[str] = []
        self._names: list[str] = []  # the other members' socket names, at the last listing
        self._direct = False  # members addressed by the channel's path (else through the descriptor)
        self._dir_mtime_ns = -1
        self._rescan_at = 0.0
        # sender address -> the pid and uid bytes of its credentials, once checked; emptied when the
        # directory changes (a member that left may have its pid reused by a stranger)
        self._trusted: dict[str, bytes] = {}
        self._pending: list[can.Message] = []
        self._foreign: deque[ForeignDatagram] = deque(maxlen=FOREIGN_KEPT)
        self._overruns = 0  # frames dropped at a full peer queue (per peer), by this object's sends
        self._port: RowPort | None = None
        self._port_peers: list[str] = []  # the peers the port's rows address
        self._next_trusted = 0  # the trusted row a new sender takes when the table is full
        self.foreign_dropped = 0  # datagrams refused for their sender
        self.bad_datagrams = 0  # datagrams that were no whole frames
        super().__init__(channel=str(self._dir), **kwargs)

    # ------------------------------------------------------------------ members

    def _members_now(self) -> list[str]:
        """The other members' socket paths; the directory is looked at again every ``RESCAN_S`` (a
        stat of the directory and of its path, and a listing only when it changed), not at every send."""
        now = time.monotonic()
        if now >= self._rescan_at:
            self._rescan_at = now + RESCAN_S
            held = os.fstat(self._dir_fd)  # the directory bound at start, wherever its path now leads
            direct = self._path_leads_to(held)
            if held.st_mtime_ns != self._dir_mtime_ns:
                self._dir_mtime_ns = held.st_mtime_ns
                self._trusted.clear()
                if self._port is not None:
                    self._port.trusted_len[:] = 0
                with os.scandir(self._via) as entries:
                    self._names = [e.name for e in entries if e.name.endswith(".sock") and e.name != self._name]
            elif direct == self._direct:
                return self._peers
            self._direct = direct
            self._peers = [self._peer_path(n) for n in self._names]
        return self._peers

    def _path_leads_to(self, held: os.stat_result) -> bool:
        """Whether the channel's path still names the directory bound at start (not renamed away, no
        symlink put in its place): only then are members addressed by it."""
        try:
            st = os.lstat(self._dir)
        except OSError:
            return False
        return stat.S_ISDIR(st.st_mode) and (st.st_dev, st.st_ino) == (held.st_dev, held.st_ino)

    def _peer_path(self, name: str) -> str:
        """A member's socket by the directory's path when it fits ``sun_path`` and still names the
        bound directory (checked at each rescan: a send through it costs half of one through
        ``/proc/self/fd``, 3.1 vs 5.9 us here), else by the directory's descriptor."""
        direct = f"{self._dir}/{name}"
        return direct if self._direct and len(os.fsencode(direct)) < _SUN_PATH else self._via + name

    def _refusal(self, address: str, pid: int, uid: int) -> str | None:
        """Why a sender is not a member (None: it is)."""
        if uid != self._uid:
            return f"uid {uid} is not the bus owner's {self._uid}"
        if not address:
            return "socket (unbound) is not in the bus directory"
        name = os.path.basename(address)  # the sender's own spelling of its path: only the name is ours to check
        if not name.startswith(f"{pid}-"):
            return f"pid {pid} sends from another member's socket {name}"
        try:
            in_dir = stat.S_ISSOCK(os.stat(self._via + name).st_mode)
        except OSError:
            in_dir = False
        if not in_dir:
            return f"socket {address} is not in the bus directory"
        if self._members is not None and pid not in self._members:
            return f"pid {pid} is not a member"
        return None

    # ------------------------------------------------------------------ python-can hooks

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame within ``timeout`` (None: wait for ever), as python-can's ``recv``; without
        filters it skips that method's per-frame debug logging (a third of a frame's cost here).

        :raises can.CanOperationError: the bus is shut down.
        """
        if self._filters:
            return super().recv(timeout)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            msg, _ = self._recv_internal(timeout)
            if msg is not None:
                return msg
            if deadline is not None:
                timeout = deadline - time.monotonic()
                if timeout <= 0:
                    return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        pending = self._pending
        if pending:
            return pending.pop(), False
        sock = self._sock
        if sock is None:
            raise can.CanOperationError(f"{self.channel_info} is shut down")
        try:
            datagram, ancillary, flags, address = sock.recvmsg(MAX_DATAGRAM, _ANCILLARY)
        except BlockingIOError:
            if timeout == 0 or not select.select((self._fd,), (), (), timeout)[0]:
                return None, False
            try:
                datagram, ancillary, flags, address = sock.recvmsg(MAX_DATAGRAM, _ANCILLARY)
            except BlockingIOError:
                return None, False  # python-can's recv() waits again for the time left
        if not self._from_member(ancillary, address, datagram, flags):
            return None, False
        if not self._queue(datagram):
            return None, False
        return pending.pop(), False

    def _queue(self, datagram: bytes | memoryview) -> bool:
        """A datagram's frames onto ``_pending`` (popped from its end); False: it was no whole frames."""
        frames = unpack(datagram, self.channel, time.time())
        if frames is None:
            self.bad_datagrams += 1
            return False
        frames.reverse()
        self._pending.extend(frames)
        return True

    def _from_member(
        self, ancillary: list[tuple[int, int, bytes]], address: str | bytes | None, datagram: Any, flags: int
    ) -> bool:
        """Whether the datagram comes whole from a member (the kernel's credentials); a refused one is
        counted and kept, a cut one (longer than the buffer) counted in ``bad_datagrams``. A sender
        once accepted is cached by its address with its credentials' pid and uid."""
        cred = ancillary[0] if ancillary else _NO_CRED  # a sender accepted before: one lookup
        if (cred[0], cred[1]) == _SCM_CRED and self._trusted.get(address) == cred[2][:8]:  # type: ignore[arg-type]
            return self._whole(flags)
        pid = uid = -1
        ids = b""
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                pid, uid, _ = _CRED.unpack_from(data)
                ids = data[:8]
        if isinstance(address, bytes):  # an abstract socket (one the kernel autobound, too)
            reason = f"abstract socket {address!r} is not in the bus directory"
            self._refuse(bytes(datagram), repr(address), pid, uid, reason)
            return False
        address = address or ""
        refusal = self._refusal(address, pid, uid)
        if refusal is not None:
            self._refuse(bytes(datagram), address, pid, uid, refusal)
            return False
        self._trusted[address] = ids
        return self._whole(flags)

    def _whole(self, flags: int) -> bool:
        if flags & socket.MSG_TRUNC:  # longer than any datagram of whole frames: it was cut
            self.bad_datagrams += 1
            return False
        return True

    def recv_rows(self, buf: memoryview, timeout: float | None) -> int:
        """One datagram of classic frames straight into ``buf`` as ``struct can_frame`` rows, within
        ``timeout`` (None: wait for ever): how many rows it holds. 0: nothing came, the datagram was
        refused or bad (counted as by ``recv``), or it holds frames of another kind, or frames that
        an earlier ``recv`` left are still waiting: those are read with ``recv()``, in order.

        :param buf: writable, at least ``MAX_DATAGRAM`` bytes (one read takes at most that much: a longer
            datagram is cut, counted in ``bad_datagrams`` and dropped, as by ``recv``).
        The bus's ``can_filters`` do not apply here (the caller takes every row, as drive firmware
        reads every frame on its bus).

        :raises can.CanOperationError: the bus is shut down.
        """
        if self._pending:
            return 0
        sock = self._sock
        if sock is None:
            raise can.CanOperationError(f"{self.channel_info} is shut down")
        if len(buf) < MAX_DATAGRAM:
            raise ValueError(f"recv_rows: buf holds {len(buf)} bytes, a datagram may hold {MAX_DATAGRAM}")
        # read first: a host's answer is there already when it looks (the arm, above it on its CPU,
        # answers before the host's send returns), and a select before the read costs 2 us
        into = (buf[:MAX_DATAGRAM],)
        try:
            size, ancillary, flags, address = sock.recvmsg_into(into, _ANCILLARY)
        except BlockingIOError:
            if timeout == 0 or not select.select((self._fd,), (), (), timeout)[0]:
                return 0
            try:
                size, ancillary, flags, address = sock.recvmsg_into(into, _ANCILLARY)
            except BlockingIOError:
                return 0
        if not self._from_member(ancillary, address, buf[:size], flags):
            return 0
        return self._rows_or_queue(buf, size)

    def _rows_or_queue(self, buf: memoryview, size: int) -> int:
        """An accepted datagram in ``buf``: how many classic rows it holds, or 0 when it was queued
        as messages (frames of another kind) or dropped as no whole frames."""
        if size and not size % CLASSIC_FRAME.size and not buf[FD_FLAGS_BYTE] & CANFD_FDF:
            return size // CLASSIC_FRAME.size
        self._queue(buf[:size])
        return 0

    # ------------------------------------------------------------------ the row port

    def row_port(self) -> RowPort | None:
        """The port a compiled reader uses (the same one on every call), its peers up to date; None
        where its C layouts (LP64, little-endian Linux: ``msghdr``, ``cmsghdr``, ``ucred``, ``pollfd``)
        are not the host's, and the reader takes the bus's Python path."""
        if self._sock is None:
            raise can.CanOperationError(f"{self.channel_info} is shut down")
        if not PORT_LAYOUT_HOLDS:
            return None
        if self._port is None:
            self._port = RowPort(
                self._fd,
                np.zeros(ADDR_BYTES, np.uint8),
                np.zeros(CONTROL_BYTES, np.uint8),
                np.zeros((TRUSTED_KEPT, TRUSTED_ROW), np.uint8),
                np.zeros(TRUSTED_KEPT, np.int64),
                np.zeros((0, ADDR_BYTES), np.uint8),
                np.zeros(0, np.int64),
                np.zeros(IO_WIDTH, np.int64),
            )
        self.refresh_port()
        return self._port

    def refresh_port(self) -> None:
        """Peers the compiled reader marked gone forgotten, the members looked up again when due
        (``RESCAN_S``, as before a send) and the port's peer rows rebuilt when they changed. Called
        by the reader's owner before each compiled call."""
        port = self._port
        if port is None:
            return
        gone = int(port.io[IO_GONE])
        if gone:
            port.io[IO_GONE] = 0
            for i, peer in enumerate(self._port_peers):
                if gone >> i & 1 and peer in self._peers:
                    self._peers.remove(peer)
        peers = self._members_now()
        if peers == self._port_peers:
            return
        self._port_peers = list(peers)
        port.peers = np.zeros((len(peers), ADDR_BYTES), np.uint8)
        port.peer_len = np.zeros(len(peers), np.int64)
        for i, peer in enumerate(peers):
            raw = _AF_UNIX + os.fsencode(peer) + b"\0"
            port.peers[i, : len(raw)] = np.frombuffer(raw, np.uint8)
            port.peer_len[i] = len(raw)

    def admit_port_datagram(self, buf: memoryview) -> int:
        """A datagram the compiled reader received into ``buf`` and left to Python (a sender not in
        the trusted table, ``msg_flags`` set, or no whole classic frames): checked as ``recv_rows``
        checks one, with the same outcome (rows it holds, or 0); an accepted sender joins the table."""
        port = self._port
        if port is None:
            raise RuntimeError("admit_port_datagram: no row port (row_port() makes it)")
        io = port.io
        size, namelen, controllen = int(io[IO_SIZE]), int(io[IO_NAMELEN]), int(io[IO_CONTROLLEN])
        ancillary = _ancillary(port.control.tobytes()[:controllen])
        address = _address(port.name.tobytes()[:namelen])
        if not self._from_member(ancillary, address, buf[:size], int(io[IO_FLAGS])):
            return 0
        cred = ancillary[0] if ancillary else _NO_CRED
        if (cred[0], cred[1]) == _SCM_CRED and namelen:
            self._trust_row(port, port.name[:namelen], cred[2][:8])
        return self._rows_or_queue(buf, size)

    def _trust_row(self, port: RowPort, name: NDArray[np.uint8], ids: bytes) -> None:
        """A sender's raw address and ids into the trusted table (a free row, else the oldest's)."""
        free = np.flatnonzero(port.trusted_len == 0)
        at = int(free[0]) if len(free) else self._next_trusted
        self._next_trusted = (at + 1) % TRUSTED_KEPT
        port.trusted[at] = 0
        port.trusted[at, : len(name)] = name
        port.trusted[at, TRUSTED_IDS:] = np.frombuffer(ids, np.uint8)
        port.trusted_len[at] = len(name)

    @property
    def overruns(self) -> int:
        """Frames dropped at a full peer queue (per peer), by this object's sends and its port's reader."""
        return self._overruns + (int(self._port.io[IO_OVERRUNS]) if self._port is not None else 0)

    @property
    def pending_frames(self) -> int:
        """Frames received but not yet read (a datagram ``recv_rows`` left for ``recv()``)."""
        return len(self._pending)

    def send_rows(self, rows: memoryview, frames: int) -> None:
        """``frames`` classic frames, already ``struct can_frame`` rows in ``rows``, as one datagram to
        every other member (never blocks: a full peer queue drops and counts them, as ``send``)."""
        if len(rows) != frames * CLASSIC_FRAME.size:
            raise ValueError(f"send_rows: {len(rows)} bytes are not {frames} frames of {CLASSIC_FRAME.size}")
        self._send_datagram(rows, frames)

    def _refuse(self, datagram: bytes, address: str, pid: int, uid: int, reason: str) -> None:
        self.foreign_dropped += 1
        frames = unpack(datagram, self.channel, 0.0) or []
        first = frames[0] if frames else None
        self._foreign.append(
            ForeignDatagram(
                pid, uid, address, reason, first.arbitration_id if first else -1, bytes(first.data) if first else b""
            )
        )

    def take_foreign(self) -> Sequence[ForeignDatagram]:
        """The refused datagrams since the last call (at most ``FOREIGN_KEPT``; ``foreign_dropped`` counts all)."""
        if not self._foreign:
            return _NONE
        out = list(self._foreign)
        self._foreign.clear()
        return out

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send to every other member; never blocks (``timeout`` is ignored: a full peer drops)."""
        self._send_datagram(_frame_bytes(msg), 1)

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """A cycle's frames as one datagram per peer (frames of both kinds: one datagram per frame)."""
        if not msgs:
            return
        fd = msgs[0].is_fd
        if any(m.is_fd is not fd for m in msgs):
            for m in msgs:
                self.send(m)
        else:
            self._send_datagram(pack(msgs), len(msgs))

    def _send_datagram(self, datagram: bytes | memoryview, frames: int) -> None:
        sock = self._sock
        if sock is None:
            raise can.CanOperationError(f"{self.channel_info} is shut down")
        send, gone = sock.sendto, None
        for peer in self._members_now():
            try:
                send(datagram, peer)
            except BlockingIOError:  # that peer's queue is full: its frames are lost, as on an overrun
                self._overruns += frames
            except (ConnectionRefusedError, FileNotFoundError, PermissionError):  # a member that left
                gone = [*(gone or ()), peer]
        for peer in gone or ():
            self._peers.remove(peer)

    def shutdown(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
            with suppress(FileNotFoundError):
                os.unlink(self._path)
            os.close(self._dir_fd)
        super().shutdown()
