"""The fixed-size cycle record and its Foxglove-viewable wire encoding (ros2msg schema + CDR).

The record dtypes are numpy structured dtypes built with ``align=True``: numpy then places every
field at a multiple of its element size, which is exactly the CDR (XCDR1) rule relative to the start
of the message body. A record's memory therefore *is* its CDR body; encoding is the 4-byte
encapsulation header followed by the record's bytes, and decoding many records is one
``np.frombuffer`` with an offset dtype. No per-field Python work either way.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

#: XCDR1 (plain CDR) little-endian encapsulation header: representation id 0x0001, options 0.
CDR_LE_HEADER = b"\x00\x01\x00\x00"

#: the record's scalar types: (ros2msg type, ``struct`` code, little-endian standard size)
_SCALAR_TYPES = {
    np.dtype("<i8"): ("int64", "q"),
    np.dtype("<u8"): ("uint64", "Q"),
    np.dtype("<f8"): ("float64", "d"),
    np.dtype("<u4"): ("uint32", "I"),
    np.dtype("<u1"): ("uint8", "B"),
    np.dtype("<i4"): ("int32", "i"),
    np.dtype("<u2"): ("uint16", "H"),
}

CYCLE_SCHEMA_NAME = "hilctl_msgs/msg/Cycle"
CAN_SCHEMA_NAME = "hilctl_msgs/msg/CanFrame"
#: payload bytes carried per CAN frame record (CAN FD maximum)
CAN_DATA_MAX = 64


@lru_cache(maxsize=16)
def cycle_dtype(n: int) -> np.dtype:
    """The per-cycle record for an arm with ``n`` joints (field order is part of the log format)."""
    if n < 1:
        raise ValueError(f"n_joints must be >= 1, got {n}")
    return np.dtype(
        [
            ("t_ns", "<i8"),  # log time of the sample (its SYNC): start epoch + link clock (simulated in lock-step)
            ("cycle", "<u8"),  # cycle index, also the MCAP sequence
            ("t_s", "<f8"),  # deployment time (s since the run began)
            ("q", "<f8", (n,)),  # measured joint positions (rad)
            ("q_filt", "<f8", (n,)),  # Kalman-filtered positions (rad)
            ("xhat", "<f8", (3 * n,)),  # observer states joint-major: x1, x2, x3 of joint 1, ...
            ("q_d", "<f8", (n,)),  # desired positions (rad)
            ("qdot_d", "<f8", (n,)),  # desired velocities (rad/s)
            ("e", "<f8", (n,)),  # tracking error (rad)
            ("r", "<f8", (n,)),  # auxiliary signal r
            ("chi", "<f8", (n,)),  # auxiliary signal chi
            ("tau_cmd", "<f8", (n,)),  # controller output (Nm)
            ("tau_applied", "<f8", (n,)),  # after host watchdogs: what went on the bus (Nm)
            ("tau_meas", "<f8", (n,)),  # drive-reported torque (Nm)
            ("q_true", "<f8", (n,)),  # simulation ground truth (rad); NaN when unknown
            ("qdot_true", "<f8", (n,)),  # simulation ground truth (rad/s); NaN when unknown
            ("nn_norm", "<f8"),  # RBF-NN weight norm
            ("lateness_s", "<f8"),  # how late the cycle started against its absolute deadline
            ("compute_s", "<f8"),  # wall time of the compute section (control law and watchdogs)
            ("overrun", "<u1"),  # 1 when the cycle missed its deadline
            ("watchdog_flags", "<u4"),  # bits of hilctl.checks.Check fired in this cycle
            ("drive_state", "<u1", (n,)),  # DriveState value per joint
            ("wall_ns", "<i8"),  # wall time of the sample (Unix-epoch ns, monotonic anchor)
            ("sync_s", "<f8"),  # wall time of the cycle's sections (hilctl_drivers.timer.SECTIONS)
            ("advance_s", "<f8"),
            ("collect_s", "<f8"),
            ("write_s", "<f8"),
            ("record_s", "<f8"),
        ],
        align=True,
    )


@lru_cache(maxsize=1)
def can_dtype() -> np.dtype:
    """One raw CAN frame as recorded on ``/hil/can``."""
    return np.dtype(
        [
            ("t_ns", "<i8"),  # log time of the frame (same clock as the cycle records)
            ("arbitration_id", "<u4"),  # 11- or 29-bit identifier
            ("is_extended", "<u1"),  # 1 for a 29-bit identifier
            ("is_fd", "<u1"),  # 1 for a CAN FD frame
            ("is_rx", "<u1"),  # 1 = received by the host, 0 = sent by the host
            ("length", "<u1"),  # valid bytes in ``data``
            ("data", "<u1", (CAN_DATA_MAX,)),  # payload, zero-padded
        ],
        align=True,
    )


def ros2msg_schema(dtype: np.dtype) -> str:
    """The ``ros2msg`` text for an aligned record dtype (fixed-size arrays, e.g. ``float64[2] q``)."""
    lines = []
    for name in dtype.names or ():
        sub = dtype.fields[name][0]  # type: ignore[index]
        base, shape = (sub.base, sub.shape) if sub.subdtype else (sub, ())
        scalar = _SCALAR_TYPES.get(base)
        if scalar is None:
            raise ValueError(f"field {name!r}: dtype {base} has no ros2msg equivalent")
        ros_type = scalar[0]
        suffix = f"[{int(np.prod(shape))}]" if shape else ""
        lines.append(f"{ros_type}{suffix} {name}")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class WireLayout:
    """How records of one aligned dtype sit in CDR message payloads."""

    dtype: np.dtype
    #: the same fields shifted by the 4-byte header; itemsize = one whole payload (a view of
    #: concatenated payloads as records: ``np.frombuffer(blob, wire_dtype)``)
    wire_dtype: np.dtype
    #: CDR body length (the record without numpy's trailing struct padding)
    body_size: int
    schema_name: str
    schema_text: str

    @property
    def payload_size(self) -> int:
        return len(CDR_LE_HEADER) + self.body_size

    def encode(self, rec: np.ndarray | np.void) -> bytes:
        """One record -> one CDR payload (header + body)."""
        return CDR_LE_HEADER + rec.tobytes()[: self.body_size]

    def encode_many(self, recs: NDArray[np.void]) -> list[bytes]:
        """Records -> payloads, sliced out of one contiguous byte copy (header column + bodies)."""
        recs = np.ascontiguousarray(recs, dtype=self.dtype)
        wire = np.empty((len(recs), self.payload_size), np.uint8)
        wire[:, :4] = np.frombuffer(CDR_LE_HEADER, np.uint8)
        wire[:, 4:] = recs.view(np.uint8).reshape(len(recs), -1)[:, : self.body_size]
        blob = wire.tobytes()
        size = self.payload_size
        return [blob[i : i + size] for i in range(0, len(blob), size)]

    def decode_many(self, payloads: bytes | bytearray | memoryview, count: int) -> NDArray[np.void]:
        """Concatenated payloads (exactly ``count`` of them) -> structured records of ``dtype``."""
        wire = np.frombuffer(payloads, np.uint8, count=count * self.payload_size).reshape(count, -1)
        if count and not (wire[:, :4] == np.frombuffer(CDR_LE_HEADER, np.uint8)).all():
            raise ValueError("payload is not XCDR1 little-endian (bad encapsulation header)")
        out = np.zeros(count, dtype=self.dtype)
        out.view(np.uint8).reshape(count, -1)[:, : self.body_size] = wire[:, 4:]
        return out


def _layout(dtype: np.dtype, schema_name: str) -> WireLayout:
    fields = dtype.fields
    assert fields is not None, "a structured dtype"
    last = max(fields.values(), key=lambda f: f[1])
    body = int(last[1]) + last[0].itemsize
    header = len(CDR_LE_HEADER)
    wire = np.dtype(
        {
            "names": list(dtype.names or ()),
            "formats": [fields[k][0] for k in dtype.names or ()],
            "offsets": [int(fields[k][1]) + header for k in dtype.names or ()],
            "itemsize": header + body,
        }
    )
    return WireLayout(dtype, wire, body, schema_name, ros2msg_schema(dtype))


@lru_cache(maxsize=16)
def cycle_layout(n: int) -> WireLayout:
    """Wire layout of ``cycle_dtype(n)`` on ``/hil/cycle``."""
    return _layout(cycle_dtype(n), CYCLE_SCHEMA_NAME)


@lru_cache(maxsize=1)
def can_layout() -> WireLayout:
    """Wire layout of ``can_dtype()`` on ``/hil/can``."""
    return _layout(can_dtype(), CAN_SCHEMA_NAME)


def record_buffer(n: int) -> np.ndarray:
    """A reusable 0-d cycle record the daemon fills in place (floats NaN, integers 0).

    ``buf["q"] = q`` writes into it without allocating; pass it to ``Recorder.record`` each cycle.
    """
    buf = np.zeros((), dtype=cycle_dtype(n))
    for name in buf.dtype.names or ():
        if buf[name].dtype.kind == "f":
            buf[name] = np.nan
    return buf


def field_packer(dtype: np.dtype, first: str, last: str) -> tuple[int, struct.Struct]:
    """(offset, layout) writing the fields ``first`` .. ``last`` of ``dtype`` (in order, padding
    skipped) with one ``pack_into(buf, offset, *values)``: a structured scalar's per-field
    assignment costs several times as much, and a cycle has a dozen of them.

    An array field takes its elements as separate values.
    """
    names = list(dtype.names or ())
    fields = dtype.fields
    assert fields is not None
    start = int(fields[first][1])
    code, at = "<", start
    for name in names[names.index(first) : names.index(last) + 1]:
        sub, offset = fields[name][0], int(fields[name][1])
        base, count = (sub.base, int(np.prod(sub.shape))) if sub.subdtype else (sub, 1)
        code += "x" * (offset - at) + (str(count) if count > 1 else "") + _SCALAR_TYPES[base][1]
        at = offset + sub.itemsize
    return start, struct.Struct(code)
