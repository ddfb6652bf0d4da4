"""``/tf`` from the arm's URDF and each cycle's q: what moves the arm in Foxglove's 3D panel.

The 3D panel (Foxglove, Lichtblick, RViz) places a URDF's links by the transforms on ``/tf``; a log
with the URDF but no ``/tf`` shows the arm frozen at q = 0. The writer process computes them, as
``robot_state_publisher`` would, from the URDF's joints (origin ``xyz``/``rpy``, ``axis``, type) and
the measured q of the cycle record, decimated to ``TF_RATE_HZ`` of log time: the control loop does
no work for it. One ``tf2_msgs/msg/TFMessage`` per kept cycle holds one ``TransformStamped`` per
joint (parent link -> child link); the frame names never change length, so the messages are
encoded in bulk like the JointStates (``ros2.FixedLayout``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hilctl.recorder import ros2

TF = "tf2_msgs/msg/TFMessage"
TF_TOPIC = "/tf"
#: transforms per second of log time: smooth motion in a 3D panel, 1/20 of the cycles at 1 kHz
TF_RATE_HZ = 50.0
_MOVING = ("revolute", "continuous", "prismatic")

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class UrdfJoint:
    """What forward kinematics needs of one URDF ``<joint>``."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]


def _floats(text: str | None, default: str) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in (text or default).split())
    return x, y, z


def urdf_joints(urdf: str) -> list[UrdfJoint]:
    """The joints of a URDF text, in document order."""
    joints = []
    for j in ET.fromstring(urdf).iter("joint"):
        origin, axis = j.find("origin"), j.find("axis")
        joints.append(
            UrdfJoint(
                name=j.get("name", ""),
                kind=j.get("type", "fixed"),
                parent=j.find("parent").get("link", "") if j.find("parent") is not None else "",  # type: ignore[union-attr]
                child=j.find("child").get("link", "") if j.find("child") is not None else "",  # type: ignore[union-attr]
                xyz=_floats(origin.get("xyz") if origin is not None else None, "0 0 0"),
                rpy=_floats(origin.get("rpy") if origin is not None else None, "0 0 0"),
                axis=_floats(axis.get("xyz") if axis is not None else None, "1 0 0"),
            )
        )
    return joints


def quat_multiply(a: Arr, b: Arr) -> Arr:
    """Hamilton product of quaternions (x, y, z, w) along the last axis."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    out: Arr = np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
    return out


def axis_angle(axis: Sequence[float], angle: Arr) -> Arr:
    """Quaternions (K, 4) of rotations by ``angle`` (K,) about the unit ``axis``."""
    u = np.asarray(axis, dtype=float)
    u = u / np.linalg.norm(u)
    half = np.asarray(angle, dtype=float)[:, None] / 2
    out: Arr = np.concatenate([np.sin(half) * u, np.cos(half)], axis=1)
    return out


def rpy_quaternion(rpy: Sequence[float]) -> Arr:
    """URDF's fixed-axis roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) as one quaternion."""
    r, p, y = rpy
    qx, qy, qz = (axis_angle(ax, np.array([v])) for ax, v in (((1, 0, 0), r), ((0, 1, 0), p), ((0, 0, 1), y)))
    out: Arr = quat_multiply(quat_multiply(qz, qy), qx)[0]
    return out


def _rotate(q: Arr, v: Arr) -> Arr:
    """Vectors ``v`` (K, 3) rotated by the unit quaternion ``q`` (4,)."""
    u, w = q[:3], q[3]
    t = 2 * np.cross(u, v)
    out: Arr = v + w * t + np.cross(u, t)
    return out


class TfEncoder:
    """``TFMessage`` payloads of a URDF's joints from the cycles' q (joints matched by name)."""

    def __init__(self, urdf: str, joint_names: Sequence[str]) -> None:
        self.joints = urdf_joints(urdf)
        index = {name: i for i, name in enumerate(joint_names)}
        missing = [j.name for j in self.joints if j.kind in _MOVING and j.name not in index]
        if missing:
            raise ValueError(f"URDF joints {missing} are not among the profile's joints {list(joint_names)}")
        self._column = [index.get(j.name) if j.kind in _MOVING else None for j in self.joints]
        cdr = ros2.Cdr().value("I", len(self.joints))
        for i, j in enumerate(self.joints):
            cdr.reserve(f"sec{i}", "<i4").reserve(f"nanosec{i}", "<u4").string(j.parent).string(j.child)
            cdr.reserve(f"t{i}", ("<f8", (3,))).reserve(f"r{i}", ("<f8", (4,)))
        self.layout = cdr.layout()

    def transforms(self, q: Arr) -> list[tuple[Arr, Arr]]:
        """Per joint: translations (K, 3) and rotations (K, 4, x y z w) of the child in the parent."""
        out = []
        for j, col in zip(self.joints, self._column):
            origin = rpy_quaternion(j.rpy)
            k = len(q)
            t = np.broadcast_to(np.asarray(j.xyz, dtype=float), (k, 3)).copy()
            r = np.broadcast_to(origin, (k, 4)).copy()
            if col is not None and j.kind == "prismatic":
                t += _rotate(origin, np.asarray(j.axis, dtype=float) * q[:, col : col + 1])
            elif col is not None:
                r = quat_multiply(r, axis_angle(j.axis, q[:, col]))
            out.append((t, r))
        return out

    def encode(self, t_ns: NDArray[np.int64], q: Arr) -> list[bytes]:
        """One ``TFMessage`` per row of (log time, q)."""
        stamps = ros2.stamps(t_ns)
        columns: dict[str, Any] = {}
        for i, (t, r) in enumerate(self.transforms(q)):
            columns[f"sec{i}"], columns[f"nanosec{i}"] = stamps["sec"], stamps["nanosec"]
            columns[f"t{i}"], columns[f"r{i}"] = t, r
        return self.layout.encode_many(len(q), columns)
