"""The emulated drives' firmware as numba kernels: one compiled call per received batch, one per physics step.

Every drive of a virtual arm lives in two rows of preallocated arrays (the ``I_*`` integer and
``F_*`` float slots below; ``hilctl_sim.drive.JointDrive`` is the readable view of one drive), so a
SYNC with its COMMANDs is handled, the drives sampled and the FEEDBACK frames encoded in one call
(``handle_frames``), and a physics step's firmware (watchdog, hold timer, torque, STATUS and
HEARTBEAT) in another (``step_torques``). The lock-step link and the arm process run these same
kernels.

Frames cross the boundary as rows of one ``uint8`` array in SocketCAN's ``struct can_frame``
layout (``ROW`` = 16 bytes: ``can_id`` u32 in native byte order with its EFF/RTR/ERR flag bits,
``len``, three zero bytes, then ``data[8]`` from byte ``DATA``), so a datagram of classic frames on
the kernel-socket bus (``hilctl_drivers.unix_bus``) is a block of rows as it lands, and the out
rows are one as they leave. The arm's counters ride as the last row of the integer array: few
arguments, as each costs the dispatcher about 0.1 us a call. ``handle_frames`` handles COMMAND,
SYNC, SESSION and ESTOP of its nodes (standard-id data frames of at most 8 bytes) and stops at
anything else (an extended, remote, error or longer frame, another kind or node), or when it
needs Python (a noise draw, a position fault, room in the out rows), saying why in
``cnt[CNT_STOP]``.

The realtime arm on the kernel-socket bus goes one step further: ``serve_rows`` waits for a
datagram (``ppoll``), receives it into the input rows with its sender's credentials
(``recvmsg``), checks the sender against the bus's trusted table (``hilctl_drivers.unix_bus``'s
``RowPort``), runs ``handle_frames`` and sends the answers to every member (``sendto``), until the
next physics deadline, returning to Python only for what the bus's Python must judge. libc is
reached through ``numba.types.ExternalFunction`` (symbols resolved by name, so the kernels stay
cacheable: a ctypes function would be a pointer constant numba cannot cache).

The protocol itself is documented by ``hilctl_drivers.codec`` (the frames, in Python, the host's
codec) and ``hilctl_sim.drive`` (the state machine). The byte layouts here repeat the codec's:
``tests/sim/test_firmware.py`` holds them equal frame by frame, and runs a lock-step deployment
with these kernels interpreted (``NUMBA_DISABLE_JIT=1``) against the compiled ones, record by record.
Each kernel and its helpers sit in this one file (numba's cache of a kernel is invalidated by its own
file's timestamp only). The protocol constants are read from the codec when a kernel compiles: a
change of them in ``codec.py`` alone needs the cache cleared (the equality tests catch a stale one),
as does a change of the row port's layout constants in ``unix_bus.py``.
"""

from __future__ import annotations

import errno
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from can.interfaces.socketcan.constants import CANFD_FDF
from numpy.typing import NDArray

from hilctl.control.compiled.lean_numba import import_numba
from hilctl_drivers import codec, unix_bus
from hilctl_drivers.base import DriveState

F = TypeVar("F", bound=Callable[..., Any])
_numba = import_numba()
_njit = _numba.njit


def _jit(fn: F, nogil: bool = False) -> F:
    """``njit(cache=True)``, or compiled per process where no cache location is writable."""
    try:
        return cast(F, _njit(cache=True, nogil=nogil)(fn))
    except RuntimeError as exc:
        warnings.warn(f"numba cache unavailable ({exc}); firmware kernels compile in every process", stacklevel=2)
        return cast(F, _njit(nogil=nogil)(fn))


def _jit_nogil(fn: F) -> F:
    """``_jit`` for a kernel that blocks: the GIL is released for the call, so the process's other
    threads (the host watch, the duration timer) run while it waits. Holding it, they would starve:
    below the arm's FIFO priority on its CPU, they never take the GIL in the instants the arm's
    thread lets it go (MuJoCo's step), and CPython asks a holder to drop it only when no one took
    it for a whole switch interval."""
    return _jit(fn, nogil=True)


# I: integer slots of a drive (int64)
I_NODE, I_STATE, I_FAULT, I_LATCHED, I_SESSION, I_HAS_SESSION = 0, 1, 2, 3, 4, 5
I_REFUSED_COMMANDS, I_REFUSED_RESETS, I_SENSOR_BAD, I_ECHO = 6, 7, 8, 9
I_PENDING, I_P_ENABLE, I_P_RESET, I_P_SEQ = 10, 11, 12, 13  # the stored command (latched on SYNC)
I_LAST_SEQ, I_HAS_LAST_SEQ = 14, 15  # the decoder's window of this node's COMMAND seq
I_NOISE_AT, I_BOX = 16, 17  # next unused noise draw; frames queued in the drive's outbox
I_WIDTH = 18
# F: float slots of a drive (float64): state, then its firmware parameters (DriveConfig)
F_TAU_APPLIED, F_LOCKOUT_UNTIL, F_TAU_CMD, F_DAMPING, F_LAST_VALID = 0, 1, 2, 3, 4
F_HOLD_START, F_NEXT_STATUS, F_NEXT_HEARTBEAT, F_NEXT_ANCHOR, F_P_TORQUE, F_P_DAMPING = 5, 6, 7, 8, 9, 10
C_TORQUE_LIMIT, C_WATCHDOG, C_HOLD_TIME, C_HOLD_DAMPING, C_HOLD_CAP = 11, 12, 13, 14, 15
C_RANGE, C_LOCKOUT, C_ANCHOR_PERIOD, C_STATUS_PERIOD, C_HEARTBEAT_PERIOD, C_NOISE = 16, 17, 18, 19, 20, 21
F_SAMPLE_Q, F_SAMPLE_QD = 22, 23  # what this SYNC's FEEDBACK reports
F_TRUE_Q, F_TRUE_QD = 24, 25  # the plant's state at the last SYNC (ground truth)
F_WIDTH = 26  # then the drive's encoder noise draws, F[k, F_WIDTH + j]
# cnt: the arm's counters and the kernels' replies, the last row of I (cnt = I[-1])
CNT_ACCEPTED, CNT_BAD_CRC, CNT_STALE_SEQ, CNT_WRONG_LENGTH, CNT_BAD_VALUE = 0, 1, 2, 3, 4
CNT_OUT, CNT_STOP, CNT_SYNCS = 5, 6, 7
CNT_WIDTH = 8
#: cnt[CNT_STOP]: why ``handle_frames`` returned before the end of its batch
STOP_DONE, STOP_PYTHON, STOP_FLUSH, STOP_NOISE, STOP_POSITION = 0, 1, 2, 3, 4
#: bytes of a frame row, ``struct can_frame``: can_id (u32, native order), len, __pad, __res0,
#: len8_dlc, then the data bytes from ``DATA``
ROW, LEN, DATA = 16, 4, 8
#: where the standard id's low and high bytes sit in ``can_id`` (native byte order)
ID_LO, ID_HI = (0, 1) if sys.byteorder == "little" else (3, 2)
_SFF_MAX = 0x7FF  # a larger can_id is an extended id or carries a flag (EFF, RTR, ERR)
#: the rows array: IN_ROWS frames handed to ``handle_frames`` (a whole unix-bus datagram of classic
#: frames: its 64 CAN FD frames' bytes), then OUT_ROWS to send, then each drive's outbox of BOX_ROWS
#: (EMCY, STATUS, HEARTBEAT between flushes: a few a step)
IN_ROWS, OUT_ROWS, BOX_ROWS = 288, 128, 16
OUT0 = IN_ROWS
BOX0 = IN_ROWS + OUT_ROWS
#: out rows a SYNC can add: every drive's POSITION and FEEDBACK and its outbox
SYNC_ROWS_PER_DRIVE = 2 + BOX_ROWS

_DISABLED, _ENABLED, _SAFE_HOLD, _FAULT, _TORQUE_OFF = (int(s) for s in DriveState)
_CLEARED, _SENSOR, _WATCHDOG, _REFUSED = (
    int(c)
    for c in (codec.EmcyCode.CLEARED, codec.EmcyCode.SENSOR, codec.EmcyCode.WATCHDOG, codec.EmcyCode.RESET_REFUSED)
)
_OVERCURRENT, _OVERTEMP = int(codec.EmcyCode.OVERCURRENT), int(codec.EmcyCode.OVERTEMP)
WATCHDOG_BIT, OVERCURRENT_BIT, OVERTEMP_BIT, SENSOR_BIT = 1, 2, 4, 8
_CRC = np.array(codec._CRC_TABLE, dtype=np.int64)
_SYNC_ID, _ESTOP_ID, _ESTOP_MAGIC = codec.SYNC_ID, codec.ESTOP_ID, codec.ESTOP_MAGIC
_COMMAND, _SESSION, _FEEDBACK, _POSITION = (
    codec.COMMAND_BASE,
    codec.SESSION_BASE,
    codec.FEEDBACK_BASE,
    codec.POSITION_BASE,
)
_EMCY, _STATUS, _HEARTBEAT = codec.EMCY_BASE, codec.STATUS_BASE, codec.HEARTBEAT_BASE
_CLAIM, _RESET = int(codec.SessionAction.CLAIM), int(codec.SessionAction.RESET)
_FLAG_ENABLE, _FLAG_RESET = codec.FLAG_ENABLE, codec.FLAG_FAULT_RESET
_STATE_MASK, _ECHO_MASK, _ECHO_SHIFT = codec.STATE_MASK, codec.SEQ_ECHO_MASK, 8 - codec.SEQ_ECHO_BITS
_POS_LSB, _VEL_LSB, _FB_TAU_LSB = (
    codec.POSITION_RAD_PER_LSB,
    codec.VELOCITY_RAD_S_PER_LSB,
    codec.FEEDBACK_TORQUE_NM_PER_LSB,
)
_TAU_LSB, _DAMPING_LSB = codec.TORQUE_NM_PER_LSB, codec.DAMPING_NMS_PER_LSB
_VEL_LIMIT = codec.VELOCITY_LIMIT_RAD_S
_I12_MAX, _I48_MAX = codec._I12_MAX, codec._I48_MAX
# STATUS as the drives send it: fault bits, no warnings, motor 35 C, drive 30 C, 48 V
_STATUS_MOTOR = 35 - codec.TEMP_OFFSET_C
_STATUS_DRIVE = 30 - codec.TEMP_OFFSET_C
_STATUS_VOLTS = round(48.0 / codec.VOLTAGE_V_PER_LSB)

U8 = NDArray[np.uint8]
I64 = NDArray[np.int64]
F64 = NDArray[np.float64]


# ---------------------------------------------------------------- frames


@_jit
def _can_id(r: U8) -> int:
    """The row's ``can_id`` (flag bits included), read in native byte order."""
    if ID_LO == 0:
        return int(r[0]) | (int(r[1]) << 8) | (int(r[2]) << 16) | (int(r[3]) << 24)
    return int(r[3]) | (int(r[2]) << 8) | (int(r[1]) << 16) | (int(r[0]) << 24)


@_jit
def _crc(row: U8) -> int:
    """CRC-8 SAE J1850 over the row's 11-bit id (2 bytes, little endian) and data bytes 0-6."""
    crc = _CRC[0xFF ^ row[ID_LO]]
    crc = _CRC[crc ^ row[ID_HI]]
    for j in range(DATA, DATA + 7):
        crc = _CRC[crc ^ row[j]]
    return int(crc ^ 0xFF)


@_jit
def _row(rows: U8, at: int, fid: int, n: int) -> U8:
    """Row ``at`` of ``rows`` set up for a standard frame of id ``fid`` and ``n`` bytes (zeroed)."""
    r: U8 = rows[at]
    for j in range(ROW):
        r[j] = 0
    r[ID_LO] = fid & 0xFF
    r[ID_HI] = fid >> 8
    r[LEN] = n
    return r


@_jit
def _put16(r: U8, at: int, v: int) -> None:
    r[DATA + at] = v & 0xFF
    r[DATA + 1 + at] = (v >> 8) & 0xFF


@_jit
def _sat(n: int, limit: int) -> int:
    return limit if n > limit else (-limit - 1 if n < -limit - 1 else n)


@_jit
def _box(I: I64, rows: U8, k: int, fid: int, n: int) -> U8:
    """A row in drive ``k``'s outbox; a full outbox keeps its last row."""
    at = I[k, I_BOX]
    if at < BOX_ROWS:
        I[k, I_BOX] = at + 1
    else:
        at = BOX_ROWS - 1
    return _row(rows, BOX0 + k * BOX_ROWS + at, fid, n)


@_jit
def _emcy(I: I64, rows: U8, k: int, code: int, t_s: float) -> None:
    """EMCY: code, error register (1 unless cleared), state, fault bits, ms stamp."""
    r = _box(I, rows, k, _EMCY + I[k, I_NODE], 8)
    _put16(r, 0, code)
    r[DATA + 2] = 1 if code else 0
    r[DATA + 3] = I[k, I_STATE]
    _put16(r, 4, I[k, I_FAULT])
    _put16(r, 6, int(t_s * 1000) & 0xFFFF)


@_jit
def _feedback(rows: U8, at: int, node: int, state: int, echo: int, q: float, qd: float, tau: float) -> None:
    """FEEDBACK: state | seq echo, the low 24 bits of the position count, velocity | torque (12 bits each), CRC."""
    r = _row(rows, at, _FEEDBACK + node, 8)
    pos = round(q / _POS_LSB) & 0xFFFFFF
    w = (_sat(round(qd / _VEL_LSB), _I12_MAX) & 0xFFF) | ((_sat(round(tau / _FB_TAU_LSB), _I12_MAX) & 0xFFF) << 12)
    r[DATA] = ((echo & _ECHO_MASK) << _ECHO_SHIFT) | (state & _STATE_MASK)
    r[DATA + 1] = pos & 0xFF
    r[DATA + 2] = (pos >> 8) & 0xFF
    r[DATA + 3] = pos >> 16
    r[DATA + 4] = w & 0xFF
    r[DATA + 5] = (w >> 8) & 0xFF
    r[DATA + 6] = w >> 16
    r[DATA + 7] = _crc(r)


@_jit
def _position(rows: U8, at: int, node: int, q: float) -> None:
    """POSITION: the whole 48-bit position count, a reserved byte, CRC."""
    r = _row(rows, at, _POSITION + node, 8)
    c = _sat(round(q / _POS_LSB), _I48_MAX) & 0xFFFFFFFFFFFF
    for j in range(6):
        r[DATA + j] = (c >> (8 * j)) & 0xFF
    r[DATA + 7] = _crc(r)


# ---------------------------------------------------------------- the state machine (drive.py's)


@_jit
def _refuse(I: I64, Fl: F64, rows: U8, k: int, t_s: float) -> None:
    """A refused reset or claim: counted; outside a lockout reported (EMCY 0xFF01) and starts one."""
    I[k, I_REFUSED_RESETS] += 1
    if t_s >= Fl[k, F_LOCKOUT_UNTIL]:
        _emcy(I, rows, k, _REFUSED, t_s)
        Fl[k, F_LOCKOUT_UNTIL] = t_s + Fl[k, C_LOCKOUT]


@_jit
def inject_fault(I: I64, rows: U8, k: int, code: int, t_s: float) -> None:
    """A drive-internal fault: FAULT at once, latched, its fault bit, EMCY."""
    I[k, I_STATE] = _FAULT
    I[k, I_LATCHED] = 1
    if code == _WATCHDOG:
        I[k, I_FAULT] |= WATCHDOG_BIT
    elif code == _OVERCURRENT:
        I[k, I_FAULT] |= OVERCURRENT_BIT
    elif code == _OVERTEMP:
        I[k, I_FAULT] |= OVERTEMP_BIT
    elif code == _SENSOR:
        I[k, I_FAULT] |= SENSOR_BIT
    _emcy(I, rows, k, code, t_s)


@_jit
def _safe_hold(I: I64, Fl: F64, k: int, t_s: float) -> None:
    I[k, I_LATCHED] = 1
    I[k, I_STATE] = _SAFE_HOLD
    Fl[k, F_HOLD_START] = t_s
    Fl[k, F_TAU_CMD] = 0.0


@_jit
def estop(I: I64, Fl: F64, t_s: float) -> None:
    """Host ESTOP: every drive latched; an active one ramps to the safe state like a watchdog trip (no EMCY)."""
    for k in range(I.shape[0] - 1):
        I[k, I_LATCHED] = 1
        if I[k, I_STATE] == _ENABLED or I[k, I_STATE] == _DISABLED:
            _safe_hold(I, Fl, k, t_s)


@_jit
def _output(I: I64, Fl: F64, k: int, qd: float) -> float:
    """The torque the drive applies in its present state, saturated at its limit."""
    state = I[k, I_STATE]
    if state == _ENABLED:
        tau = Fl[k, F_TAU_CMD] - Fl[k, F_DAMPING] * qd
        lim = Fl[k, C_TORQUE_LIMIT]
    elif state == _SAFE_HOLD:
        tau = -Fl[k, C_HOLD_DAMPING] * qd
        lim = min(Fl[k, C_HOLD_CAP], Fl[k, C_TORQUE_LIMIT])
    else:
        return 0.0
    return float(lim if tau > lim else (-lim if tau < -lim else tau))


@_jit
def _next_tick(due_s: float, period_s: float, t_s: float) -> float:
    """Next due time on the fixed grid; after a long gap restart from now instead of bursting."""
    due_s += period_s
    return due_s if due_s > t_s else t_s + period_s


@_jit
def _clamp(x: float, limit: float) -> float:
    """``x`` within +-``limit``; 0 for NaN (what a drive reports of a sensor it cannot read)."""
    return min(max(x, -limit), limit) if x == x else 0.0


@_jit
def _on_command(I: I64, Fl: F64, rows: U8, k: int, r: U8, t_s: float) -> None:
    """A valid COMMAND (CRC good, new seq): stored for the next SYNC, and it feeds the watchdog. A
    fault reset by COMMAND while latched is a refused reset; an enable, a refused command."""
    flags = int(r[DATA + 2])
    enable, fault_reset = (flags & _FLAG_ENABLE) != 0, (flags & _FLAG_RESET) != 0
    if I[k, I_LATCHED]:
        if fault_reset:
            _refuse(I, Fl, rows, k, t_s)
        elif enable:
            I[k, I_REFUSED_COMMANDS] += 1
    tau = int(r[DATA]) | (int(r[DATA + 1]) << 8)
    I[k, I_PENDING] = 1
    I[k, I_P_ENABLE] = 1 if enable else 0
    I[k, I_P_RESET] = 1 if fault_reset else 0
    I[k, I_P_SEQ] = int(r[DATA + 5])
    Fl[k, F_P_TORQUE] = (tau - ((tau & 0x8000) << 1)) * _TAU_LSB
    Fl[k, F_P_DAMPING] = (int(r[DATA + 3]) | (int(r[DATA + 4]) << 8)) * _DAMPING_LSB
    Fl[k, F_LAST_VALID] = t_s


@_jit
def on_session(I: I64, Fl: F64, rows: U8, k: int, session: int, action: int, t_s: float) -> None:
    """A SESSION frame: a claim of a free drive, or a reset of the latch by its owner."""
    own = I[k, I_HAS_SESSION] != 0 and session == I[k, I_SESSION]
    latched = I[k, I_LATCHED] != 0
    if action == _CLAIM:
        if own and not latched:
            return  # its owner's claim again (sent on a late answer): nothing changes hands
        if latched or I[k, I_STATE] != _DISABLED:
            _refuse(I, Fl, rows, k, t_s)  # in use or latched: a claim never takes a drive from its owner
        else:
            I[k, I_SESSION] = session
            I[k, I_HAS_SESSION] = 1
        return
    if not latched:
        if not own:
            _refuse(I, Fl, rows, k, t_s)
        return
    if t_s < Fl[k, F_LOCKOUT_UNTIL] or not own:
        _refuse(I, Fl, rows, k, t_s)
    elif not I[k, I_SENSOR_BAD]:  # a sensor still out of range keeps the fault
        I[k, I_STATE] = _DISABLED
        I[k, I_FAULT] = 0
        I[k, I_LATCHED] = 0
        _emcy(I, rows, k, _CLEARED, t_s)


@_jit
def _latch(I: I64, Fl: F64, k: int, t_s: float) -> None:
    """SYNC: the stored command takes effect (enable/disable, torque, damping) until the next one."""
    if not I[k, I_PENDING]:
        return
    I[k, I_PENDING] = 0
    I[k, I_ECHO] = I[k, I_P_SEQ] & _ECHO_MASK
    enable, state = I[k, I_P_ENABLE] != 0, I[k, I_STATE]
    if enable and state == _DISABLED and not I[k, I_LATCHED] and I[k, I_HAS_SESSION]:
        I[k, I_STATE] = _ENABLED
        Fl[k, F_LAST_VALID] = t_s
    elif not enable and state == _ENABLED:
        I[k, I_STATE] = _DISABLED
    Fl[k, F_TAU_CMD] = Fl[k, F_P_TORQUE] if I[k, I_STATE] == _ENABLED else 0.0
    Fl[k, F_DAMPING] = Fl[k, F_P_DAMPING]


@_jit
def _flush_box(I: I64, rows: U8) -> None:
    """Every drive's outbox into the out rows, drive by drive."""
    cnt = I[I.shape[0] - 1]
    at = OUT0 + cnt[CNT_OUT]
    for k in range(I.shape[0] - 1):
        for j in range(I[k, I_BOX]):
            rows[at] = rows[BOX0 + k * BOX_ROWS + j]
            at += 1
        I[k, I_BOX] = 0
    cnt[CNT_OUT] = at - OUT0


@_jit
def _sync(t_s: float, qpos: F64, qvel: F64, qs: F64, I: I64, Fl: F64, rows: U8) -> None:
    """SYNC: the plant sampled (ground truth), each drive latches its command and samples its sensor
    (``qs``, plus encoder noise); out go the POSITION frames that are due, every FEEDBACK, then what
    the drives queued. A reading the frames cannot carry (or NaN) is a sensor fault."""
    nd = I.shape[0] - 1
    cnt = I[nd]
    cnt[CNT_SYNCS] += 1
    at = OUT0 + cnt[CNT_OUT]
    for k in range(nd):
        Fl[k, F_TRUE_Q] = qpos[k]
        Fl[k, F_TRUE_QD] = qvel[k]
    for k in range(nd):  # POSITION rows first (each ahead of the FEEDBACKs)
        _latch(I, Fl, k, t_s)
        draw = 0.0
        if Fl[k, C_NOISE] > 0:
            draw = Fl[k, F_WIDTH + I[k, I_NOISE_AT]]
            I[k, I_NOISE_AT] += 1
        q, qd, limit = qs[k] + draw, qvel[k], Fl[k, C_RANGE]
        bad = not (-limit <= q <= limit and -_VEL_LIMIT <= qd <= _VEL_LIMIT)
        I[k, I_SENSOR_BAD] = 1 if bad else 0
        if bad:
            if not I[k, I_FAULT] & SENSOR_BIT:
                inject_fault(I, rows, k, _SENSOR, t_s)
            q = _clamp(q, limit)
            qd = _clamp(qd, _VEL_LIMIT)
        Fl[k, F_SAMPLE_Q] = q
        Fl[k, F_SAMPLE_QD] = qd
        if I[k, I_STATE] != _ENABLED or t_s >= Fl[k, F_NEXT_ANCHOR]:
            Fl[k, F_NEXT_ANCHOR] = _next_tick(Fl[k, F_NEXT_ANCHOR], Fl[k, C_ANCHOR_PERIOD], t_s)
            _position(rows, at, I[k, I_NODE], q)
            at += 1
    for k in range(nd):
        qd = Fl[k, F_SAMPLE_QD]
        _feedback(rows, at, I[k, I_NODE], I[k, I_STATE], I[k, I_ECHO], Fl[k, F_SAMPLE_Q], qd, _output(I, Fl, k, qd))
        at += 1
    cnt[CNT_OUT] = at - OUT0
    _flush_box(I, rows)


@_jit
def _drive_of(I: I64, base: int, fid: int) -> int:
    """The index of the drive whose frame of kind ``base`` has id ``fid``, or -1."""
    node = fid - base
    if 1 <= node <= 7:
        for k in range(I.shape[0] - 1):
            if I[k, I_NODE] == node:
                return k
    return -1


@_jit
def handle_frames(
    rows: U8, n: int, start: int, t_s: float, qpos: F64, qvel: F64, qs: F64, I: I64, Fl: F64, defer_sync: bool
) -> int:
    """Handle input rows ``start..n-1`` in order at time ``t_s``; return the index of the first
    row not handled (``n`` when all were), with the reason in ``cnt[CNT_STOP]``.

    COMMAND (CRC, then the seq window: new when 1..127 ahead of the last accepted one), SYNC,
    SESSION and ESTOP of these drives are handled here, and every rejection is counted as the
    codec's ``Decoder`` counts it. Anything else (an extended id, a remote or error frame, a
    ``len`` above 8, another kind, another node) is left to Python (``STOP_PYTHON``), as is a
    SYNC while ``defer_sync`` (position faults: ``STOP_POSITION``), one that needs fresh noise
    draws (``STOP_NOISE``) or more room in the out rows (``STOP_FLUSH``).
    """
    nd = I.shape[0] - 1
    cnt = I[nd]
    cnt[CNT_STOP] = STOP_DONE
    i = start
    while i < n:
        r = rows[i]
        fid, ln = _can_id(r), int(r[LEN])
        if fid > _SFF_MAX or ln > 8:
            cnt[CNT_STOP] = STOP_PYTHON
            return i
        if fid == _SYNC_ID:
            if ln != 1:
                cnt[CNT_WRONG_LENGTH] += 1
                i += 1
                continue
            if cnt[CNT_OUT] + nd * SYNC_ROWS_PER_DRIVE > OUT_ROWS:
                cnt[CNT_STOP] = STOP_FLUSH
                return i
            for k in range(nd):
                if Fl[k, C_NOISE] > 0 and I[k, I_NOISE_AT] >= Fl.shape[1] - F_WIDTH:
                    cnt[CNT_STOP] = STOP_NOISE
                    return i
            if defer_sync:  # checked last: a SYNC deferred for its positions is handled by the next call
                cnt[CNT_STOP] = STOP_POSITION
                return i
            cnt[CNT_ACCEPTED] += 1
            _sync(t_s, qpos, qvel, qs, I, Fl, rows)
            i += 1
            continue
        if fid == _ESTOP_ID:
            if ln != 2:
                cnt[CNT_WRONG_LENGTH] += 1
            elif r[DATA] != _ESTOP_MAGIC:
                cnt[CNT_BAD_VALUE] += 1
            else:
                cnt[CNT_ACCEPTED] += 1
                estop(I, Fl, t_s)
            i += 1
            continue
        k = _drive_of(I, _COMMAND, fid)
        if k >= 0:
            if I[k, I_STATE] != _ENABLED:
                I[k, I_HAS_LAST_SEQ] = 0  # a re-arming drive accepts a restarted host's seq
            if ln != 8:
                cnt[CNT_WRONG_LENGTH] += 1
            elif _crc(r) != r[DATA + 7]:
                cnt[CNT_BAD_CRC] += 1
            elif I[k, I_HAS_LAST_SEQ] and not 0 < ((int(r[DATA + 5]) - I[k, I_LAST_SEQ]) & 0xFF) < 128:
                cnt[CNT_STALE_SEQ] += 1
            else:
                I[k, I_LAST_SEQ] = int(r[DATA + 5])
                I[k, I_HAS_LAST_SEQ] = 1
                cnt[CNT_ACCEPTED] += 1
                _on_command(I, Fl, rows, k, r, t_s)
            i += 1
            continue
        k = _drive_of(I, _SESSION, fid)
        if k < 0:
            cnt[CNT_STOP] = STOP_PYTHON
            return i
        if ln != 8:
            cnt[CNT_WRONG_LENGTH] += 1
        elif _crc(r) != r[DATA + 7]:
            cnt[CNT_BAD_CRC] += 1
        elif r[DATA + 4] != _CLAIM and r[DATA + 4] != _RESET:
            cnt[CNT_BAD_VALUE] += 1
        else:
            cnt[CNT_ACCEPTED] += 1
            session = int(r[DATA]) | (int(r[DATA + 1]) << 8) | (int(r[DATA + 2]) << 16) | (int(r[DATA + 3]) << 24)
            on_session(I, Fl, rows, k, session, int(r[DATA + 4]), t_s)
        i += 1
    return n


@_jit
def step_torques(t_s: float, qvel: F64, I: I64, Fl: F64, rows: U8, tau: F64) -> int:
    """One physics step's firmware at ``t_s``: the watchdog (only an ENABLED drive checks it: host
    silence beyond its timeout is SAFE_HOLD and EMCY 0x8130), the hold timer (SAFE_HOLD then
    TORQUE_OFF), each drive's torque into ``tau``, STATUS and HEARTBEAT when due; every queued frame
    goes to the out rows. Returns how many rows they hold."""
    for k in range(I.shape[0] - 1):
        if I[k, I_STATE] == _ENABLED and t_s - Fl[k, F_LAST_VALID] > Fl[k, C_WATCHDOG]:
            I[k, I_FAULT] |= WATCHDOG_BIT
            _safe_hold(I, Fl, k, t_s)
            _emcy(I, rows, k, _WATCHDOG, t_s)
        if I[k, I_STATE] == _SAFE_HOLD and t_s - Fl[k, F_HOLD_START] >= Fl[k, C_HOLD_TIME]:
            I[k, I_STATE] = _TORQUE_OFF
        applied = _output(I, Fl, k, qvel[k])
        Fl[k, F_TAU_APPLIED] = applied
        tau[k] = applied
        if t_s >= Fl[k, F_NEXT_STATUS]:
            Fl[k, F_NEXT_STATUS] = _next_tick(Fl[k, F_NEXT_STATUS], Fl[k, C_STATUS_PERIOD], t_s)
            r = _box(I, rows, k, _STATUS + I[k, I_NODE], 8)
            _put16(r, 0, I[k, I_FAULT])
            r[DATA + 4] = _STATUS_MOTOR
            r[DATA + 5] = _STATUS_DRIVE
            _put16(r, 6, _STATUS_VOLTS)
        if t_s >= Fl[k, F_NEXT_HEARTBEAT]:
            Fl[k, F_NEXT_HEARTBEAT] = _next_tick(Fl[k, F_NEXT_HEARTBEAT], Fl[k, C_HEARTBEAT_PERIOD], t_s)
            _box(I, rows, k, _HEARTBEAT + I[k, I_NODE], 1)[DATA] = I[k, I_STATE]
    _flush_box(I, rows)
    return int(I[I.shape[0] - 1, CNT_OUT])


# ---------------------------------------------------------------- the realtime arm's bus, in one call

# libc, resolved by name when a kernel is linked (a ctypes pointer would make it uncacheable);
# pointers pass as integers (``array.ctypes.data``), the same register on LP64
_t = _numba.types
_ppoll = _t.ExternalFunction("ppoll", _t.int32(_t.uintp, _t.uintp, _t.uintp, _t.uintp))
_recvmsg = _t.ExternalFunction("recvmsg", _t.intp(_t.int32, _t.uintp, _t.int32))
_sendto = _t.ExternalFunction("sendto", _t.intp(_t.int32, _t.uintp, _t.uintp, _t.int32, _t.uintp, _t.uint32))
_clock_gettime = _t.ExternalFunction("clock_gettime", _t.int32(_t.int32, _t.uintp))
_errno_location = _t.ExternalFunction("__errno_location", _t.CPointer(_t.int32)())
_CLOCK_MONOTONIC, _POLLIN, _MSG_DONTWAIT = 1, 1, 0x40
_EINTR, _EAGAIN = errno.EINTR, errno.EAGAIN
#: a send refused for good: the member left (its socket gone or refusing); any other error is a
#: frame dropped and counted, as a queue that is full
_GONE = (errno.ECONNREFUSED, errno.ENOENT, errno.EACCES, errno.EPERM)
_SOL_SOCKET, _SCM_CREDENTIALS = 1, 2
_FD_FLAGS_BYTE = unix_bus.FD_FLAGS_BYTE
#: scratch words (int64) of ``serve_rows``: struct msghdr (7 words), iovec (2), pollfd (1), timespec (2)
_MSG, _IOV, _POLLFD, _TS = 0, 7, 9, 10
SCRATCH_WORDS = 12
#: ``serve_rows``'s answer: the deadline came; a datagram waits for ``admit_port_datagram``; the
#: kernel stopped at row ``io[IO_AT]`` of ``io[IO_ROWS]``; a signal came; a receive error
#: (``io[IO_ERRNO]``)
SERVE_DEADLINE, SERVE_ADMIT, SERVE_KERNEL, SERVE_SIGNAL, SERVE_ERROR = 0, 1, 2, 3, 4
#: the io slots of serve_rows's own: the rows of a kernel stop and where it stopped, when the last
#: datagram woke the loop and when the last one with a SYNC did (CLOCK_MONOTONIC ns)
IO_ROWS, IO_AT, IO_WOKE_NS, IO_SYNC_NS = range(unix_bus.IO_READER, unix_bus.IO_READER + 4)
_IO_SIZE, _IO_NAMELEN, _IO_CONTROLLEN, _IO_FLAGS = (
    unix_bus.IO_SIZE,
    unix_bus.IO_NAMELEN,
    unix_bus.IO_CONTROLLEN,
    unix_bus.IO_FLAGS,
)
_IO_OVERRUNS, _IO_GONE, _IO_ERRNO = unix_bus.IO_OVERRUNS, unix_bus.IO_GONE, unix_bus.IO_ERRNO
_TRUSTED_IDS = unix_bus.TRUSTED_IDS


@_jit
def _now_ns(w: I64) -> int:
    _clock_gettime(_CLOCK_MONOTONIC, w[_TS:].ctypes.data)
    return int(w[_TS] * 1_000_000_000 + w[_TS + 1])


@_jit
def _trusted(name: U8, namelen: int, control: U8, controllen: int, trusted: U8, trusted_len: I64) -> bool:
    """Whether the sender is in the trusted table: its address and its credentials' pid and uid
    (the first control message, SCM_CREDENTIALS, as every datagram of a SO_PASSCRED socket has)."""
    if controllen < 16 + 12 or namelen <= 0:
        return False
    level = int(control[8]) | (int(control[9]) << 8) | (int(control[10]) << 16) | (int(control[11]) << 24)
    kind = int(control[12]) | (int(control[13]) << 8) | (int(control[14]) << 16) | (int(control[15]) << 24)
    if level != _SOL_SOCKET or kind != _SCM_CREDENTIALS:  # (read little-endian: elsewhere Python checks)
        return False
    for e in range(trusted_len.shape[0]):
        if trusted_len[e] != namelen:
            continue
        row = trusted[e]
        same = True
        for j in range(namelen):
            if row[j] != name[j]:
                same = False
                break
        for j in range(8):
            if row[_TRUSTED_IDS + j] != control[16 + j]:
                same = False
                break
        if same:
            return True
    return False


@_jit
def _send_out(fd: int, rows: U8, I: I64, peers: U8, peer_len: I64, io: I64) -> None:
    """The out rows as one datagram to every peer, never blocking: a peer that left (refused, no
    socket) is marked gone (``io[IO_GONE]``, a bit per peer); any other failure, a full queue first,
    counts the frames in ``io[IO_OVERRUNS]``."""
    cnt = I[I.shape[0] - 1]
    n = cnt[CNT_OUT]
    cnt[CNT_OUT] = 0
    if n == 0:
        return
    data = rows[OUT0:].ctypes.data
    for p in range(peer_len.shape[0]):
        if _sendto(fd, data, n * ROW, _MSG_DONTWAIT, peers[p].ctypes.data, peer_len[p]) < 0:
            e = _errno_location()[0]
            if e in _GONE and p < 63:
                io[_IO_GONE] |= 1 << p
            else:
                io[_IO_OVERRUNS] += n


@_jit_nogil
def serve_rows(
    fd: int,
    deadline_ns: int,
    w: I64,
    name: U8,
    control: U8,
    trusted: U8,
    trusted_len: I64,
    peers: U8,
    peer_len: I64,
    io: I64,
    rows: U8,
    t_s: float,
    qpos: F64,
    qvel: F64,
    I: I64,
    Fl: F64,
) -> int:
    """The realtime arm until ``deadline_ns`` (CLOCK_MONOTONIC): each datagram of a trusted member
    (a ``hilctl_drivers.unix_bus.RowPort``) received into the input rows, handled by
    ``handle_frames`` at ``t_s`` and answered, with no Python; blocks in ``ppoll`` between them.

    Returns for anything else (``SERVE_*``): the deadline, a datagram for Python to check
    (``admit_port_datagram``: a sender not in the table, ``msg_flags`` set, no whole classic
    frames), a kernel stop (Python finishes the rows), a signal (Python's handlers run), an error."""
    nbytes = IN_ROWS * ROW
    while True:
        left = deadline_ns - _now_ns(w)
        if left <= 0:
            return SERVE_DEADLINE
        w[_TS] = left // 1_000_000_000
        w[_TS + 1] = left % 1_000_000_000
        w[_POLLFD] = fd | (_POLLIN << 32)  # struct pollfd: fd, events, revents (0)
        got = _ppoll(w[_POLLFD:].ctypes.data, 1, w[_TS:].ctypes.data, 0)
        if got < 0:
            e = _errno_location()[0]
            if e == _EINTR:
                return SERVE_SIGNAL
            io[_IO_ERRNO] = e
            return SERVE_ERROR
        if got == 0:
            continue  # the deadline came: the clock says so above
        woke = _now_ns(w)
        w[_IOV] = rows.ctypes.data
        w[_IOV + 1] = nbytes
        w[_MSG] = name.ctypes.data
        w[_MSG + 1] = name.shape[0]  # msg_namelen (its padding word zeroed)
        w[_MSG + 2] = w[_IOV:].ctypes.data
        w[_MSG + 3] = 1
        w[_MSG + 4] = control.ctypes.data
        w[_MSG + 5] = control.shape[0]
        w[_MSG + 6] = 0  # msg_flags
        size = _recvmsg(fd, w.ctypes.data, _MSG_DONTWAIT)
        if size < 0:
            e = _errno_location()[0]
            if e == _EAGAIN:
                continue
            if e == _EINTR:
                return SERVE_SIGNAL
            io[_IO_ERRNO] = e
            return SERVE_ERROR
        namelen, controllen, flags = w[_MSG + 1] & 0xFFFFFFFF, w[_MSG + 5], w[_MSG + 6] & 0xFFFFFFFF
        io[_IO_SIZE], io[_IO_NAMELEN], io[_IO_CONTROLLEN], io[_IO_FLAGS] = size, namelen, controllen, flags
        io[IO_WOKE_NS] = woke
        if flags or not _trusted(name, namelen, control, controllen, trusted, trusted_len):
            return SERVE_ADMIT
        if size == 0 or size % ROW or rows[0, _FD_FLAGS_BYTE] & CANFD_FDF:
            return SERVE_ADMIT  # frames of another kind (or none): Python queues them as messages
        n = size // ROW
        syncs = I[I.shape[0] - 1, CNT_SYNCS]
        i = handle_frames(rows, n, 0, t_s, qpos, qvel, qpos, I, Fl, False)
        if I[I.shape[0] - 1, CNT_SYNCS] != syncs:
            io[IO_SYNC_NS] = woke
        if i < n:
            io[IO_ROWS], io[IO_AT] = n, i
            return SERVE_KERNEL
        _send_out(fd, rows, I, peers, peer_len, io)


_warm_s: list[float] = []


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel with the argument types the arm passes,
    before any frame is timed: the seconds this process spent on it (the first call; later ones
    return the same). A cold cache costs seconds, which a drive's enable handshake or a host's
    start timeout must never wait for."""
    if not _warm_s:
        t0 = time.perf_counter()
        I = np.zeros((2, I_WIDTH), dtype=np.int64)
        Fl = np.zeros((1, F_WIDTH + 1))
        rows = np.zeros((BOX0 + BOX_ROWS, ROW), dtype=np.uint8)
        q = np.zeros(1)
        handle_frames(rows, 0, 0, 0.0, q, q, q, I, Fl, False)
        step_torques(0.0, q, I, Fl, rows, q)
        inject_fault(I, rows, 0, _OVERCURRENT, 0.0)
        w, io, z = np.zeros(SCRATCH_WORDS, np.int64), np.zeros(unix_bus.IO_WIDTH, np.int64), np.zeros(0, np.uint8)
        b = np.zeros((1, unix_bus.ADDR_BYTES), np.uint8)
        serve_rows(-1, 0, w, z, z, rows, io, b, io, io, rows, 0.0, q, q, I, Fl)  # deadline passed: no I/O
        _warm_s.append(time.perf_counter() - t0)
    return _warm_s[0]
