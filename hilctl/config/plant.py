"""The plant's shared parts: the arm model, the simulated arm's truth, its disturbances and noise.

The profile's ``arm.model`` and ``sim`` sections, the virtual arm (``hilctl_sim.virtual_arm``) and
the closed-loop harness (``hilctl_sim.closed_loop``) use these models for the arm model and the
disturbance; the scales, timestep, seed and sensor noise are still declared again by the virtual
arm's and the harness's own configs (docs/architecture.md).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from hilctl.bounds import FiniteFloat
from hilctl.control.model import TwoLinkParams
from hilctl_sim.faults import FaultConfig

#: the physics step of the virtual arm and the harness (RK4): the paper's fixed-step 1 ms
DEFAULT_TIMESTEP_S = 1e-3
#: smallest mass, length and scale factor a profile takes: the scaled plant's tip inertia
#: m l^2 / 4 stays at least 2.5e-13 kg m^2, far above MuJoCo's mjMINVAL (1e-15) below which it
#: refuses a body, and the controller's inverse of M(q) stays finite (5e-324 kg divided by zero)
MIN_MASS_KG = 0.01
MIN_LENGTH_M = 0.01
MIN_SCALE = 0.01
#: smallest physics step: 100 steps per 1 kHz cycle (1e-300 s asked for 1e297 of them)
MIN_TIMESTEP_S = 1e-5


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TwoLinkModelConfig(_Section):
    """The paper's 2-link rigid-body model (section 6), as ``hilctl.control.model.TwoLinkParams``."""

    # discriminator for future arm models
    kind: Literal["two-link"] = "two-link"
    # tip mass of link 1
    m1_kg: FiniteFloat = Field(1.7, ge=MIN_MASS_KG, le=1000)
    # tip mass of link 2
    m2_kg: FiniteFloat = Field(2.0, ge=MIN_MASS_KG, le=1000)
    # length of link 1
    l1_m: FiniteFloat = Field(0.41, ge=MIN_LENGTH_M, le=10)
    # length of link 2
    l2_m: FiniteFloat = Field(0.41, ge=MIN_LENGTH_M, le=10)
    # viscous friction F = viscous * qdot
    viscous_nms: FiniteFloat = Field(0.5, ge=0, le=1000)
    # gravity; 0 when the drives compensate gravity in firmware (the host then models none)
    g_m_s2: FiniteFloat = Field(9.8, ge=0, le=100)

    @property
    def n_joints(self) -> int:
        return 2

    def params(self) -> TwoLinkParams:
        return TwoLinkParams(self.m1_kg, self.m2_kg, self.l1_m, self.l2_m, self.g_m_s2, self.viscous_nms)


class GaussianTorqueNoise(_Section):
    """tau_plant = sat(tau) + w, w ~ N(mean, variance) i.i.d. per physics step and joint (SPEC 3.16)."""

    # discriminator for future disturbance kinds
    kind: Literal["gaussian"] = "gaussian"
    # mean of w (the paper's non-ideal case: 5)
    mean_nm: FiniteFloat = Field(ge=-1000, le=1000)
    # variance of w (the paper's 5 means a std of sqrt(5))
    variance_nm2: FiniteFloat = Field(ge=0, le=1e6)
    # w is zero before this time (the paper's 15 s)
    start_s: FiniteFloat = Field(0.0, ge=0)
    # how w enters: "add" (SPEC 3.16: tau_plant = sat(tau) + w, the default) or "subtract" (eq. 4 reads
    # T_d on the left of M qddot + ... + T_d = tau: tau_plant = sat(tau) - w); the readings disagree
    sign: Literal["add", "subtract"] = "add"

    @property
    def active(self) -> bool:
        return self.mean_nm != 0.0 or self.variance_nm2 > 0.0

    @property
    def factor(self) -> float:
        """+1 or -1: what a draw of w is multiplied by before it reaches the plant."""
        return 1.0 if self.sign == "add" else -1.0


class SensorNoise(_Section):
    """Noise the virtual drives add to what they report."""

    # std of white noise on the reported positions (the encoder's jitter)
    position_std_rad: FiniteFloat = Field(0.0, ge=0, le=1)


class SimConfig(_Section):
    """The virtual arm: the true plant behind the bus, its disturbances, sensor noise and faults."""

    # true plant = (true_model or arm.model) with every mass times this
    mass_scale: FiniteFloat = Field(1.0, ge=MIN_SCALE, le=100)
    # true plant = (true_model or arm.model) with every length times this
    length_scale: FiniteFloat = Field(1.0, ge=MIN_SCALE, le=100)
    # explicit true parameters; None = the nominal model
    true_model: TwoLinkModelConfig | None = None
    # initial joint positions of the plant; None = q_d(0)
    q0_rad: tuple[FiniteFloat, ...] | None = None
    # torque disturbance added after the drives' saturation
    disturbance: GaussianTorqueNoise | None = None
    # noise on what the drives report
    sensor_noise: SensorNoise = SensorNoise()
    # physics step (RK4); the control period must be a whole number of steps
    timestep_s: FiniteFloat = Field(DEFAULT_TIMESTEP_S, ge=MIN_TIMESTEP_S, le=0.01)
    # seed of every random draw of the virtual arm
    seed: int = Field(0, ge=0)
    # faults to inject into the link and the drives (``hilctl_sim.faults``)
    faults: FaultConfig = FaultConfig()

    def plant_params(self, nominal: TwoLinkModelConfig) -> TwoLinkParams:
        """The true plant: (true_model or the nominal model) scaled by the sim's factors."""
        return (self.true_model or nominal).params().scaled(self.mass_scale, self.length_scale)


def steps_per_period(period_s: float, timestep_s: float) -> int | None:
    """Physics steps in one control period, or None when the period is not a whole number of them."""
    steps = period_s / timestep_s
    n = round(steps)
    return n if n >= 1 and abs(steps - n) <= 1e-9 * max(1.0, steps) else None


#: the paper's non-ideal case (section 6): N(5, 5) Nm added to the torque from t = 15 s
PAPER_TORQUE_NOISE = GaussianTorqueNoise(mean_nm=5.0, variance_nm2=5.0, start_s=15.0)
