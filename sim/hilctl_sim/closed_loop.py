"""Closed-loop harness: a ``Controller`` against the MuJoCo arm in simulated time.

Each sample (rate ``rate_hz``): measure q (+ seeded Gaussian sensor noise), ``compute``, saturate to
+-``saturation_nm`` (the actuator), ``advance`` with the applied torque, then hold that torque for
the sample's physics steps (1 ms RK4). From ``disturbance.start_s`` on, seeded Gaussian torque noise
is added after the saturation, drawn per physics step and joint (SPEC 3 item 16). The run stops early
and is flagged as diverged when any value stops being finite or the state leaves ``diverge_rad``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, model_validator

from hilctl.config.plant import DEFAULT_TIMESTEP_S, GaussianTorqueNoise, steps_per_period
from hilctl.control.base import Controller
from hilctl.control.model import TwoLinkParams
from hilctl_sim.plant import MujocoArm

Arr = NDArray[np.float64]


class Scenario(BaseModel):
    """What the plant is and what happens to it; the controller is built separately."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # plant masses = nominal * this (the paper's non-ideal case: 1.5)
    mass_scale: float = Field(1.0, gt=0)
    # plant lengths = nominal * this (the paper's non-ideal case: 1.5; SPEC 3 item 13)
    length_scale: float = Field(1.0, gt=0)
    # actuator limit |tau_applied| <= this (Nm): one for every joint or one per joint; None =
    # unlimited (the nominal case)
    saturation_nm: PositiveFloat | tuple[PositiveFloat, ...] | None = None
    # torque noise after the saturation (the profile's sim.disturbance); None = none
    disturbance: GaussianTorqueNoise | None = None
    # std of Gaussian noise on measured q (rad); 0 = ideal sensor
    sensor_noise_std_rad: float = Field(0.0, ge=0)
    # controller sample rate (Hz); the physics step must divide the period
    rate_hz: float = Field(1000.0, gt=0)
    # simulated duration (s)
    duration_s: float = Field(20.0, gt=0)
    # initial joint positions (rad); the arm starts at rest
    q0: tuple[float, ...] = (0.5, 0.5)
    # physics step (s); the paper's 1 ms
    physics_dt_s: float = Field(DEFAULT_TIMESTEP_S, gt=0)
    # seed of the disturbance and sensor-noise generators
    seed: int = 0
    # |q| or |qdot| beyond this counts as diverged
    diverge_rad: float = Field(1e3, gt=0)

    @model_validator(mode="after")
    def _period_is_whole_physics_steps(self) -> Scenario:
        if steps_per_period(1.0 / self.rate_hz, self.physics_dt_s) is None:
            raise ValueError(f"rate_hz={self.rate_hz} needs a whole number of physics steps of {self.physics_dt_s} s")
        return self

    @property
    def steps_per_sample(self) -> int:
        steps = steps_per_period(1.0 / self.rate_hz, self.physics_dt_s)
        assert steps is not None  # checked at construction
        return steps

    def plant_params(self, nominal: TwoLinkParams | None = None) -> TwoLinkParams:
        return (nominal or TwoLinkParams()).scaled(self.mass_scale, self.length_scale)


@dataclass
class Metrics:
    """Summary figures of a run; per-joint lists, torques in Nm."""

    rmse_after_settle_rad: list[float]
    max_abs_error_rad: list[float]
    max_abs_tau_cmd_nm: list[float]
    max_abs_tau_applied_nm: list[float]
    fraction_at_limit: list[float]
    diverged: bool
    diverged_at_s: float | None


@dataclass
class ClosedLoopResult:
    """Time series at the sample instants (rows = samples, columns = joints)."""

    label: str
    scenario: Scenario
    t: Arr
    q: Arr
    q_d: Arr
    e: Arr
    vel_est_error: Arr
    tau_cmd: Arr
    tau_applied: Arr
    nn_norm: Arr
    diverged: bool = False
    diverged_at_s: float | None = None
    wall_s: float = field(default=0.0)
    # the auxiliary signal chi (eq. 21; zeros for a controller without it)
    chi: Arr = field(default_factory=lambda: np.zeros((0, 0)))

    @classmethod
    def from_samples(
        cls,
        label: str,
        scenario: Scenario,
        t: Arr,
        out: dict[str, Arr],
        nn: Arr,
        done: int,
        diverged_at_s: float | None,
        wall_s: float,
    ) -> ClosedLoopResult:
        """The first ``done`` samples of a harness's buffers (``out`` keyed as both harnesses fill them)."""
        s = slice(0, done)
        return cls(
            label=label,
            scenario=scenario,
            t=t[s],
            q=out["q"][s],
            q_d=out["q_d"][s],
            e=out["e"][s],
            vel_est_error=out["v"][s],
            tau_cmd=out["tc"][s],
            tau_applied=out["ta"][s],
            nn_norm=nn[s],
            diverged=diverged_at_s is not None,
            diverged_at_s=diverged_at_s,
            wall_s=wall_s,
            chi=out["chi"][s],
        )

    def metrics(self, settle_s: float = 2.0) -> Metrics:
        """RMS error after ``settle_s``, peaks, share of samples with |tau_cmd| at or over the limit."""
        sel = self.t >= settle_s
        e_s = self.e[sel] if sel.any() else self.e[-1:]
        lim = self.scenario.saturation_nm
        if lim is not None and len(self.t):
            at = (np.abs(self.tau_cmd) >= np.asarray(lim)).mean(axis=0)
        else:
            at = np.zeros(self.e.shape[1])

        def peak(x: Arr) -> list[float]:
            return np.abs(x).max(axis=0).tolist() if len(x) else [float("nan")] * self.e.shape[1]

        return Metrics(
            rmse_after_settle_rad=np.sqrt((e_s**2).mean(axis=0)).tolist(),
            max_abs_error_rad=peak(self.e),
            max_abs_tau_cmd_nm=peak(self.tau_cmd),
            max_abs_tau_applied_nm=peak(self.tau_applied),
            fraction_at_limit=np.asarray(at, dtype=float).tolist(),
            diverged=self.diverged,
            diverged_at_s=self.diverged_at_s,
        )


def run_closed_loop(
    controller: Controller,
    scenario: Scenario,
    nominal: TwoLinkParams | None = None,
) -> ClosedLoopResult:
    """Run ``controller`` (built for the nominal model and its reference) on the scenario's plant.

    ``nominal`` is the parameter set the scenario's scales apply to (default: the paper's arm).
    """

    plant = MujocoArm(scenario.plant_params(nominal), scenario.physics_dt_s)
    n = plant.n
    if controller.n != n or len(scenario.q0) != n:
        raise ValueError(f"controller has {controller.n} joints, plant {n}, q0 {len(scenario.q0)}")
    q0 = np.array(scenario.q0, dtype=float)
    plant.reset(q0)
    period = 1.0 / scenario.rate_hz
    k_sub = scenario.steps_per_sample
    n_samples = round(scenario.duration_s * scenario.rate_hz)
    rng = np.random.default_rng(scenario.seed)
    noise_rng = np.random.default_rng([scenario.seed, 1])
    dist = scenario.disturbance
    lim = None if scenario.saturation_nm is None else np.broadcast_to(np.asarray(scenario.saturation_nm, float), n)
    out = {k: np.full((n_samples, n), np.nan) for k in ("q", "q_d", "e", "v", "tc", "ta", "chi")}
    t_arr: Arr = np.arange(n_samples, dtype=np.float64) * period
    nn = np.full(n_samples, np.nan)
    diverged_at: float | None = None
    wall0 = time.perf_counter()
    done = 0
    with np.errstate(all="ignore"):
        for k in range(n_samples):
            t = t_arr[k]
            q_true = plant.q
            q_meas = q_true
            if scenario.sensor_noise_std_rad:
                q_meas = q_true + noise_rng.normal(0.0, scenario.sensor_noise_std_rad, n)
            if k == 0:
                controller.reset(t, q_meas)
            try:
                tau = controller.compute(t, q_meas)
                tel = controller.telemetry()
                tau_a = np.clip(tau, -lim, lim) if lim is not None else tau
                controller.advance(tau_a, period)
            except (OverflowError, FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError):
                diverged_at = t
                break
            out["q"][k], out["q_d"][k], out["e"][k] = q_true, tel.q_d, q_true - tel.q_d
            out["v"][k] = tel.xhat[:, 1] - plant.qdot
            out["tc"][k], out["ta"][k], out["chi"][k] = tau, tau_a, tel.chi
            nn[k] = tel.nn_norm
            done = k + 1
            if not (np.isfinite(tau).all() and np.isfinite(tel.xhat).all() and np.isfinite(tel.nn_norm)):
                diverged_at = t
                break
            if dist is not None and t + period > dist.start_s:
                for j in range(k_sub):
                    tj = t + j * scenario.physics_dt_s
                    w = rng.normal(dist.mean_nm, np.sqrt(dist.variance_nm2), n) if tj >= dist.start_s else 0.0
                    plant.step(tau_a + dist.factor * w, 1)
            else:
                plant.step(tau_a, k_sub)
            state = np.concatenate([plant.q, plant.qdot])
            if not np.all(np.abs(state) < scenario.diverge_rad):
                diverged_at = t + period
                break
    wall = time.perf_counter() - wall0
    return ClosedLoopResult.from_samples(controller.label, scenario, t_arr, out, nn, done, diverged_at, wall)
