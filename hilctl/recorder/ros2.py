"""Standard ROS 2 messages beside the cycle record: CDR encoders and rosbag2's channel metadata.

The writer derives these from the cycle records and CAN frames it already has, so ROS 2 tools
(rosbags, ``ros2 bag``, Foxglove) read a log with no plug-in. ``JointState`` and ``can_msgs/Frame``
have one payload size for a whole run (the joint names and the ``rx``/``tx`` frame id never change
length), so they are encoded in bulk: a byte template per message, the varying fields written
through a numpy view (``FixedLayout``), no per-message Python. Rare messages (events, CAN FD) go
through the small ``Cdr`` builder one at a time.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hilctl.recorder.record import CDR_LE_HEADER

JOINT_STATE = "sensor_msgs/msg/JointState"
CAN_FRAME = "can_msgs/msg/Frame"
CAN_FD_FRAME = "ros2_socketcan_msgs/msg/FdFrame"
LOG = "rcl_interfaces/msg/Log"

#: JointState topics: measured, desired, simulation truth
JOINT_STATES_TOPIC = "/joint_states"
DESIRED_TOPIC = "/hil/joint_states/desired"
TRUE_TOPIC = "/hil/joint_states/true"
JOINT_STATE_TOPICS = (JOINT_STATES_TOPIC, DESIRED_TOPIC, TRUE_TOPIC)
#: classic CAN payload bytes (``can_msgs/msg/Frame.data`` is ``uint8[8]``)
CLASSIC_DATA_MAX = 8
#: ``header.frame_id`` of a CAN frame: its direction seen from the host
FRAME_ID_RX, FRAME_ID_TX = "rx", "tx"
#: ``rcl_interfaces/msg/Log`` levels per event kind (the constants of Log.msg)
LOG_LEVELS = {"state": 20, "info": 20, "link": 30, "watchdog": 30, "fault": 40}

_INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE as rosbag2 writes it


def qos_profiles(*, depth: int = 10, durability: str = "volatile", lifespan: tuple[int, int] = _INFINITE) -> str:
    """``offered_qos_profiles`` channel metadata: one reliable keep-last publisher, in the YAML
    form rosbag2 (QoS serialisation version 9, Jazzy) writes; rosbag2 uses it to re-create the
    publisher on ``ros2 bag play``."""

    def duration(key: str, value: tuple[int, int]) -> str:
        return f"  {key}:\n    sec: {value[0]}\n    nsec: {value[1]}\n"

    return (
        f"- history: keep_last\n  depth: {depth}\n  reliability: reliable\n"
        f"  durability: {durability}\n"
        + duration("deadline", _INFINITE)
        + duration("lifespan", lifespan)
        + "  liveliness: automatic\n"
        + duration("liveliness_lease_duration", _INFINITE)
        + "  avoid_ros_namespace_conventions: false"
    )


#: what a default rclcpp publisher offers
DEFAULT_QOS = qos_profiles()
#: what rcl's ``/rosout`` publisher offers (``rcl_qos_profile_rosout_default``)
ROSOUT_QOS = qos_profiles(depth=1000, durability="transient_local", lifespan=(10, 0))


class Cdr:
    """A little-endian XCDR1 payload under construction; alignment counts from the body start."""

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE_HEADER)
        self.fields: list[tuple[str, np.dtype, int]] = []

    def _align(self, size: int) -> None:
        self.buf += bytes(-(len(self.buf) - len(CDR_LE_HEADER)) % size)

    def value(self, fmt: str, v: Any) -> Cdr:
        """One primitive (``struct`` format without byte order, e.g. ``"I"``)."""
        self._align(struct.calcsize(fmt))
        self.buf += struct.pack("<" + fmt, v)
        return self

    def string(self, s: str) -> Cdr:
        data = s.encode() + b"\0"
        self.value("I", len(data)).buf += data
        return self

    def octets(self, data: bytes) -> Cdr:
        """A ``uint8[]`` sequence."""
        self.value("I", len(data)).buf += data
        return self

    def stamp(self, t_ns: int) -> Cdr:
        """A ``builtin_interfaces/Time``."""
        sec, nanosec = divmod(t_ns, 1_000_000_000)
        return self.value("i", sec).value("I", nanosec)

    def reserve(self, name: str, dtype: Any) -> Cdr:
        """Leave room for a field ``FixedLayout.encode_many`` fills in bulk."""
        dt = np.dtype(dtype)
        self._align(dt.base.itemsize)
        self.fields.append((name, dt, len(self.buf)))
        self.buf += bytes(dt.itemsize)
        return self

    def layout(self) -> FixedLayout:
        names, formats, offsets = zip(*self.fields)
        dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": len(self.buf)})
        return FixedLayout(np.frombuffer(bytes(self.buf), np.uint8), dtype)


@dataclass(frozen=True)
class FixedLayout:
    """A message type whose payloads all have one size: constant bytes plus varying fields."""

    template: NDArray[np.uint8]
    #: the varying fields at their payload offsets; itemsize = the payload size
    dtype: np.dtype

    def encode_many(self, count: int, columns: Mapping[str, ArrayLike]) -> list[bytes]:
        """``count`` payloads, field ``k`` of payload ``i`` taken from ``columns[k][i]``."""
        out = np.empty(count, self.dtype)
        out.view(np.uint8).reshape(count, -1)[:] = self.template
        for name, column in columns.items():
            out[name] = column
        blob, size = out.tobytes(), self.dtype.itemsize
        return [blob[i : i + size] for i in range(0, len(blob), size)]

    def decode_many(self, payloads: bytes, count: int) -> NDArray[np.void]:
        """Concatenated payloads -> their varying fields (the constant bytes are checked)."""
        wire = np.frombuffer(payloads, np.uint8, count=count * self.dtype.itemsize)
        const = np.ones(self.dtype.itemsize, bool)
        for name in self.dtype.names or ():
            dt, off = self.dtype.fields[name][:2]  # type: ignore[index]
            const[off : off + dt.itemsize] = False
        if (wire.reshape(count, self.dtype.itemsize)[:, const] != self.template[const]).any():
            raise ValueError("payload does not match the message layout")
        return np.frombuffer(payloads, self.dtype, count=count)


def stamps(t_ns: NDArray[np.int64]) -> dict[str, NDArray[Any]]:
    """``header.stamp`` columns from log times."""
    sec, nanosec = np.divmod(t_ns, 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


@lru_cache(maxsize=8)
def joint_state_layout(names: tuple[str, ...]) -> FixedLayout:
    """``sensor_msgs/msg/JointState`` with these names and every array full (NaN = unknown):
    readers differ on padding before an empty ``float64[]``, a full one is unambiguous."""
    n = len(names)
    cdr = Cdr().reserve("sec", "<i4").reserve("nanosec", "<u4").string("").value("I", n)
    for name in names:
        cdr.string(name)
    for field in ("position", "velocity", "effort"):
        cdr.value("I", n).reserve(field, ("<f8", (n,)))
    return cdr.layout()


def joint_state_columns(recs: NDArray[np.void]) -> dict[str, tuple[dict[str, Any], NDArray[np.bool_]]]:
    """Per JointState topic: its columns from the cycle records (by field name) and which rows
    to publish. Measured velocity is the observer's estimate (``xhat`` x2); the true state only
    where the simulation knows it."""
    every = np.ones(len(recs), bool)
    known = ~np.isnan(recs["q_true"]).any(axis=1)

    def cols(pos: str, vel: NDArray[Any], effort: str) -> dict[str, Any]:
        return {**stamps(recs["t_ns"]), "position": recs[pos], "velocity": vel, "effort": recs[effort]}

    return {
        JOINT_STATES_TOPIC: (cols("q", recs["xhat"][:, 1::3], "tau_meas"), every),
        DESIRED_TOPIC: (cols("q_d", recs["qdot_d"], "tau_cmd"), every),
        TRUE_TOPIC: (cols("q_true", recs["qdot_true"], "tau_applied"), known),
    }


@lru_cache(maxsize=1)
def can_frame_layout() -> FixedLayout:
    """``can_msgs/msg/Frame`` with ``header.frame_id`` ``rx`` or ``tx`` (the same length)."""
    cdr = Cdr().reserve("sec", "<i4").reserve("nanosec", "<u4").value("I", 3)
    cdr.reserve("frame_id", "S2").buf += b"\0"
    cdr.reserve("id", "<u4")
    for name in ("is_rtr", "is_extended", "is_error", "dlc"):
        cdr.reserve(name, "u1")
    return cdr.reserve("data", ("u1", (CLASSIC_DATA_MAX,))).layout()


def can_frame_columns(frames: NDArray[np.void]) -> dict[str, Any]:
    """``can_msgs/msg/Frame`` columns from classic frames of ``can_dtype()``."""
    return {
        **stamps(frames["t_ns"]),
        "frame_id": np.where(frames["is_rx"] != 0, FRAME_ID_RX.encode(), FRAME_ID_TX.encode()),
        "id": frames["arbitration_id"],
        "is_rtr": 0,
        "is_extended": frames["is_extended"],
        "is_error": 0,
        "dlc": frames["length"],
        "data": frames["data"][:, :CLASSIC_DATA_MAX],
    }


def encode_fd_frame(frame: np.void) -> bytes:
    """One CAN FD frame of ``can_dtype()`` -> ``ros2_socketcan_msgs/msg/FdFrame``."""
    n = int(frame["length"])
    cdr = Cdr().stamp(int(frame["t_ns"])).string(FRAME_ID_RX if frame["is_rx"] else FRAME_ID_TX)
    cdr.value("I", int(frame["arbitration_id"])).value("?", bool(frame["is_extended"]))
    cdr.value("?", False).value("B", n).octets(frame["data"][:n].tobytes())
    return bytes(cdr.buf)


def encode_log(t_ns: int, kind: str, text: str) -> bytes:
    """One event -> ``rcl_interfaces/msg/Log``: logger ``hilctl.<kind>``, the JSON as ``msg``."""
    cdr = Cdr().stamp(t_ns).value("B", LOG_LEVELS.get(kind, 20))
    cdr.string(f"hilctl.{kind}").string(text).string("").string("").value("I", 0)
    return bytes(cdr.buf)


def joint_names(metadata: Mapping[str, str], n: int) -> tuple[str, ...]:
    """The profile's joint names from the ``joints`` metadata (JSON list), else ``joint1``..."""
    try:
        names = json.loads(metadata["joints"])
    except (KeyError, ValueError):
        names = None
    if isinstance(names, list) and len(names) == n and all(isinstance(x, str) for x in names):
        return tuple(names)
    return tuple(f"joint{i + 1}" for i in range(n))
