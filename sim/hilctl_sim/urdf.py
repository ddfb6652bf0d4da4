"""The arm's URDF, generated from the same ``TwoLinkParams`` as its MJCF (``sim/plant.py``).

Foxglove's 3D panel and ROS tools (``robot_state_publisher``, RViz) read URDF, not MJCF; the log
carries this text (attachment ``robot.urdf`` and topic ``/robot_description``) so a log alone shows
the arm moving. Same geometry as the MJCF: vertical x-z plane, both joints about -y at the link
roots, point masses with inertia ``I_i`` at the tips. No MuJoCo import: a real-arm host has none.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from hilctl.control.model import TwoLinkParams

if TYPE_CHECKING:
    from hilctl.config.profile import Profile

LINK_RADIUS_M = 0.02  # the MJCF's capsule radius


@dataclass(frozen=True)
class JointLimits:
    """What URDF's ``<limit>`` says of one joint (the profile's watchdog limits)."""

    name: str
    lower_rad: float
    upper_rad: float
    effort_nm: float
    velocity_rad_s: float


def _link(name: str, length_m: float, mass_kg: float, inertia: float) -> str:
    half, rot = length_m / 2, f"0 {math.pi / 2!r} 0"  # URDF cylinders lie along z: turn them onto x
    return f"""  <link name="{name}">
    <inertial>
      <origin xyz="{length_m!r} 0 0" rpy="0 0 0"/>
      <mass value="{mass_kg!r}"/>
      <inertia ixx="{inertia!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" izz="{inertia!r}"/>
    </inertial>
    <visual>
      <origin xyz="{half!r} 0 0" rpy="{rot}"/>
      <geometry><cylinder radius="{LINK_RADIUS_M}" length="{length_m!r}"/></geometry>
      <material name="{name}_grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <collision>
      <origin xyz="{half!r} 0 0" rpy="{rot}"/>
      <geometry><cylinder radius="{LINK_RADIUS_M}" length="{length_m!r}"/></geometry>
    </collision>
  </link>
"""


def _joint(limits: JointLimits, parent: str, child: str, x_m: float, damping: float) -> str:
    return f"""  <joint name={quoteattr(limits.name)} type="revolute">
    <parent link="{parent}"/>
    <child link="{child}"/>
    <origin xyz="{x_m!r} 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="{limits.lower_rad!r}" upper="{limits.upper_rad!r}" effort="{limits.effort_nm!r}" \
velocity="{limits.velocity_rad_s!r}"/>
    <dynamics damping="{damping!r}"/>
  </joint>
"""


def two_link_urdf(p: TwoLinkParams, joints: Sequence[JointLimits], name: str = "hilctl-2link") -> str:
    """URDF text of the paper's arm: ``base_link`` fixed at the origin, ``link1``, ``link2``; the
    joints carry the profile's names (so joint-state messages drive them) and limits."""
    if len(joints) != 2:
        raise ValueError(f"the two-link arm has 2 joints, got {len(joints)} joint limits")
    j1, j2 = joints
    return (
        f'<?xml version="1.0"?>\n<robot name={quoteattr(name)}>\n'
        '  <link name="base_link"/>\n'
        + _link("link1", p.l1_m, p.m1_kg, p.i1)
        + _link("link2", p.l2_m, p.m2_kg, p.i2)
        + _joint(j1, "base_link", "link1", 0.0, p.viscous_nms)
        + _joint(j2, "link1", "link2", p.l1_m, p.viscous_nms)
        + "</robot>\n"
    )


def profile_urdf(profile: Profile) -> str:
    """The URDF of the arm a profile deploys: the simulated plant (what the MJCF is built from)
    when there is one, else the nominal model; joint names and limits from ``arm.joints``."""
    model = profile.arm.model
    params = profile.sim.plant_params(model) if profile.sim is not None else model.params()
    limits = [
        JointLimits(j.name, j.position_min_rad, j.position_max_rad, j.torque_limit_nm, j.velocity_limit_rad_s)
        for j in profile.arm.joints
    ]
    return two_link_urdf(params, limits)
