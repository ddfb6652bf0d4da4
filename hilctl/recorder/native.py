"""Foxglove-native messages beside the ROS 2 ones: named joint series and the robot description.

``sensor_msgs/JointState`` keeps names and values in parallel arrays, so a Foxglove Plot path can
only pick a joint by index (``/joint_states.position[0]``). ``foxglove.JointStates`` is an array of
``{name, position, velocity, acceleration, effort}`` objects: the path
``/hil/joints.joints[:]{name=="elbow"}.position`` names the joint, and the 3D panel's URDF layer
moves the robot from it. It is written in its ROS 2 form (``foxglove_msgs/msg/JointStates``, CDR)
so the file stays a ROS 2 bag. The URDF goes on ``/robot_description`` as ``std_msgs/msg/String``,
the topic ``robot_state_publisher`` latches it on.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hilctl.recorder import ros2

JOINT_STATES = "foxglove_msgs/msg/JointStates"
JOINTS_TOPIC = "/hil/joints"
STRING = "std_msgs/msg/String"
ROBOT_DESCRIPTION_TOPIC = "/robot_description"
#: what robot_state_publisher offers on /robot_description: latched (transient_local), depth 1
ROBOT_DESCRIPTION_QOS = ros2.qos_profiles(depth=1, durability="transient_local")
URDF_ATTACHMENT = "robot.urdf"


@lru_cache(maxsize=8)
def joint_states_layout(names: tuple[str, ...]) -> ros2.FixedLayout:
    """``foxglove_msgs/msg/JointStates`` with these names; per joint the four float64 in order
    position, velocity, acceleration, effort (field ``j<i>``)."""
    cdr = ros2.Cdr().reserve("sec", "<i4").reserve("nanosec", "<u4").value("I", len(names))
    for i, name in enumerate(names):
        cdr.string(name).reserve(f"j{i}", ("<f8", (4,)))
    return cdr.layout()


def joint_states_columns(recs: NDArray[np.void]) -> dict[str, Any]:
    """Measured state per joint: ``q``, the observer's velocity (``xhat`` x2), no acceleration,
    the drive-reported torque."""
    velocity = recs["xhat"][:, 1::3]
    columns: dict[str, Any] = ros2.stamps(recs["t_ns"])
    for i in range(recs["q"].shape[1]):
        columns[f"j{i}"] = np.stack(
            [recs["q"][:, i], velocity[:, i], np.full(len(recs), np.nan), recs["tau_meas"][:, i]], axis=1
        )
    return columns


def encode_string(text: str) -> bytes:
    """One ``std_msgs/msg/String``."""
    return bytes(ros2.Cdr().string(text).buf)
