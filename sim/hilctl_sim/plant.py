"""The MuJoCo 2-link plant, generated from the same parameters as the analytic model.

Vertical x-z plane, gravity -z, joints about -y so that positive q raises the arm (G = +m g l cos q).
Point masses at the link tips with inertia I_i about the tip, joint damping = the paper's F = 0.5 qd,
RK4 at 1 ms, no contacts: the mass matrix and bias forces equal ``TwoLinkModel`` to round-off.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from hilctl.control.model import TwoLinkParams

Vec = NDArray[np.float64]


def two_link_mjcf(p: TwoLinkParams, timestep_s: float = 1e-3) -> str:
    """MJCF text of the paper's arm; a parameter change gives the mismatch cases."""
    r = 0.02
    return f"""<mujoco model="hilctl-2link">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{timestep_s!r}" integrator="RK4" gravity="0 0 {-p.g_m_s2!r}">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="joint1" type="hinge" axis="0 -1 0" damping="{p.viscous_nms!r}"/>
      <inertial pos="{p.l1_m!r} 0 0" mass="{p.m1_kg!r}" diaginertia="{p.i1!r} {p.i1!r} {p.i1!r}"/>
      <geom type="capsule" fromto="0 0 0 {p.l1_m!r} 0 0" size="{r}" contype="0" conaffinity="0"/>
      <body name="link2" pos="{p.l1_m!r} 0 0">
        <joint name="joint2" type="hinge" axis="0 -1 0" damping="{p.viscous_nms!r}"/>
        <inertial pos="{p.l2_m!r} 0 0" mass="{p.m2_kg!r}" diaginertia="{p.i2!r} {p.i2!r} {p.i2!r}"/>
        <geom type="capsule" fromto="0 0 0 {p.l2_m!r} 0 0" size="{r}" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor1" joint="joint1" gear="1"/>
    <motor name="motor2" joint="joint2" gear="1"/>
  </actuator>
</mujoco>
"""


class MujocoArm:
    """The simulated arm: set torque, step, read true state. Time is simulated seconds."""

    def __init__(self, params: TwoLinkParams | None = None, timestep_s: float = 1e-3) -> None:
        self.params = params or TwoLinkParams()
        self.model = mujoco.MjModel.from_xml_string(two_link_mjcf(self.params, timestep_s))
        self.data = mujoco.MjData(self.model)
        self._M = np.zeros((self.model.nv, self.model.nv))
        self._ctrl = self.data.ctrl  # a view of MjData's buffer, bound once: each attribute read builds a new one
        self._time_s = 0.0  # data.time after the last step/reset: read several times a cycle

    @property
    def n(self) -> int:
        return int(self.model.nu)

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time_s(self) -> float:
        return self._time_s

    @property
    def q(self) -> Vec:
        return np.array(self.data.qpos, dtype=np.float64)

    @property
    def qdot(self) -> Vec:
        return np.array(self.data.qvel, dtype=np.float64)

    def reset(self, q0: Vec, qdot0: Vec | None = None) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = 0.0 if qdot0 is None else qdot0
        mujoco.mj_forward(self.model, self.data)
        self._time_s = float(self.data.time)

    def step(self, tau_nm: Vec, n_steps: int = 1) -> None:
        """Apply ``tau_nm`` (zero-order hold) for ``n_steps`` physics steps."""
        self._ctrl[:] = tau_nm
        mujoco.mj_step(self.model, self.data, n_steps)
        self._time_s = float(self.data.time)

    def mass_matrix(self) -> NDArray[np.float64]:
        """Dense M(q) at the current state (MuJoCo 4: ``mj_fullM(m, d, dst)``)."""
        mujoco.mj_fullM(self.model, self.data, self._M)
        return self._M.copy()

    def bias_forces(self) -> Vec:
        """C(q, qd) qd + G(q) at the current state (excludes the joint damping)."""
        return np.array(self.data.qfrc_bias, dtype=np.float64)

    def set_state(self, q: Vec, qdot: Vec) -> None:
        """Set the state and recompute derived quantities without stepping."""
        self.data.qpos[:] = q
        self.data.qvel[:] = qdot
        mujoco.mj_forward(self.model, self.data)
