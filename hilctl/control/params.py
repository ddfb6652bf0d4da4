"""Parameter models of the controllers and of the Kalman front end (defaults = the paper's simulation).

Each kind's module registers its model (``hilctl.control.registry``); the profile's ``controller``
is the union of the registered models, discriminated by ``kind``, so a profile picks a controller by
name. Per-joint gains are tuples (one entry per joint).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, field_validator

PerJoint = tuple[PositiveFloat, ...]


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class KalmanParams(_Frozen):
    """Constant-velocity Kalman filter on measured positions, one identical filter per joint (SPEC 5)."""

    # off = feed raw measurements to the controller (the simulation's ideal sensor)
    enabled: bool = True
    # white-acceleration noise of the CV model; larger tracks faster, filters less
    sigma_a_rad_s2: float = Field(2.0, gt=0)
    # position measurement noise std (encoder quantisation / jitter)
    sigma_q_rad: float = Field(1e-3, gt=0)
    # prior std of the velocity at reset (the arm may not start at rest)
    initial_velocity_std_rad_s: float = Field(1.0, gt=0)


class ControllerFields(_Frozen):
    """What every controller has."""

    # the kind's name; each kind's model narrows it to a literal with that default
    kind: str
    # compiled (numba) kernels, or the pure-Python reference they are tested equal to
    core: Literal["compiled", "reference"] = "compiled"


class _EsoFields(ControllerFields):
    """The fal-ESO settings (SPEC 2 steps 6-7), shared by every controller that uses the observer."""

    # observer bandwidth l; linear-region poles scale with it
    l: float = Field(130.0, gt=0)
    # ESO gains (k1, k2, k3); (3, 3, 1) puts a triple pole at -l (SPEC 3 item 1)
    eso_gains: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (3.0, 3.0, 1.0)
    # disturbance scaling B_f: d-hat = B_f * x3 (SPEC 3 items 2-3); 200 suits the non-ideal case
    b_f: float = Field(50.0, gt=0)
    # fal exponent parameter; theta_j = j*theta - (j - 1) must stay positive
    theta: float = Field(0.7, gt=2 / 3, lt=1)
    # joint-velocity bound beta (|qdot| <= beta); enters a = alpha/(1+2beta) and the bound S
    beta: float = Field(1.5, gt=0)
    # position bound beta_q in S (SPEC 2 step 7)
    beta_q_rad: float = Field(math.pi, gt=0)
    # ellipsoid projection of the observer derivative (eqs. 16-17); off for ablation
    eso_projection: bool = True
    # also rescale x-hat back onto the ellipsoid after each step (SPEC 3 item 5 guard)
    eso_rescale: bool = False
    # start x1-hat at the first measured q (SPEC 3 item 14) or at zero as the paper writes
    observer_init: Literal["first-measurement", "zero"] = "first-measurement"
    # RK4 sub-steps per sample; "auto" keeps |lambda_max| * h <= rk4_lambda_h_max
    substeps: int | Literal["auto"] = "auto"
    # stability/accuracy margin of "auto" (RK4's real-axis limit is 2.78)
    rk4_lambda_h_max: float = Field(0.5, gt=0, le=2.5)

    @field_validator("substeps")
    @classmethod
    def _positive_substeps(cls, v: int | str) -> int | str:
        if isinstance(v, int) and v < 1:
            raise ValueError("substeps must be >= 1 or 'auto'")
        return v


class EsoRbfParams(_EsoFields):
    """The paper's controller: fal-ESO + tanh auxiliary signals + RBF-NN (eqs. 13-32, section 6 gains)."""

    # discriminator of the profile's controller union
    kind: Literal["eso-rbf"] = "eso-rbf"
    # K1 of eqs. (21) and (32), per joint
    K1: PerJoint = (1.8, 1.8)
    # K2 of eq. (21), per joint
    K2: PerJoint = (49.8, 49.8)
    # alpha of eqs. (20)-(21): tracking-error weight
    alpha: float = Field(11.0, gt=0)
    # NN output share iota_i of tau_N: |NN_i| <= iota_i * tau_N (eq. 37); 0 = no NN term, the paper's
    # model-based special case (the projection holds W at 0 and the clip makes the output exactly 0)
    iota: tuple[Annotated[float, Field(ge=0, le=1)], ...] = (0.5, 0.5)
    # actuator limit tau_N used in the NN bound (the plant/watchdog saturates separately)
    tau_n_nm: float = Field(40.0, gt=0)
    # adaptation gain, Gamma = gamma * I
    gamma: float = Field(30.0, gt=0)
    # sigma-modification leakage rho of eq. (31)
    rho: float = Field(0.001, ge=0)
    # RBF "variance" p (see rbf_width)
    p: float = Field(1.5, gt=0)
    # number of RBF neurons N
    n_neurons: int = Field(30, ge=1)
    # centres c_j evenly on [lo, hi] times the all-ones vector (SPEC 3 item 9)
    centre_range: tuple[float, float] = (-3.0, 3.0)
    # "variance": exp(-|z-c|^2/(2p)); "width": exp(-|z-c|^2/(2p^2)) (SPEC 3 item 9)
    rbf_width: Literal["variance", "width"] = "variance"
    # velocity error: x2-hat - qdot_d (SPEC item 7) or d/dt x1-hat - qdot_d (with injection)
    velocity_error: Literal["x2", "x1dot"] = "x2"
    # final clip of each NN output to +-iota_i*tau_N (SPEC 3 item 10)
    nn_clip: bool = True


class PidParams(ControllerFields):
    """The experiment's baseline: per-joint PID on the Kalman-filtered position (SPEC 5)."""

    # discriminator of the profile's controller union
    kind: Literal["pid"] = "pid"
    # proportional gain (Nm/rad)
    kp: float = Field(3.5, ge=0)
    # integral gain (Nm/(rad s))
    ki: float = Field(0.5, ge=0)
    # derivative gain on the filtered velocity (Nm s/rad)
    kd: float = Field(4.1, ge=0)
    # add Go(q); the real arm's drives most likely compensated gravity (SPEC 5)
    gravity_compensation: bool = True


class RobustAdaptiveParams(_EsoFields):
    """Stand-in for the paper's ref. 38: Slotine-Li adaptive + PD + robust tanh term (SPEC 4)."""

    # discriminator of the profile's controller union
    kind: Literal["robust-adaptive"] = "robust-adaptive"
    # position gain Kp; Lambda = Kp/Kd
    kp: float = Field(10.6, gt=0)
    # velocity gain Kd
    kd: float = Field(15.1, gt=0)
    # boundary-layer width Kr of tanh(s/Kr) ("Kr = 0002" read as 0.002, SPEC 3 item 15)
    kr: float = Field(0.002, gt=0)
    # adaptation gain of the robust amplitude beta-hat
    k_beta: float = Field(10.0, ge=0)
    # adaptation gain of the dynamic parameters theta-hat
    gamma_q: float = Field(16.5, ge=0)
    # integral gain of z-hat
    gamma_z: float = Field(12.5, ge=0)
    # velocity fed to the law: the ESO's x2-hat (fair comparison) or the Kalman filter's
    velocity_source: Literal["eso", "kalman"] = "eso"
