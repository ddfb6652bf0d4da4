"""One point of a campaign, run in whichever process or worker picks it up.

A point is a profile plus ``--set`` overrides and a reading:

- ``sampled``: a lock-step deployment through the whole stack (driver, CAN codec, virtual arm, host
  watchdogs, recorder), its own MCAP in the campaign's folder; the torque computed at a SYNC acts one
  period later, as on the bus.
- ``continuous``: the closed-loop harness (``hilctl_sim.closed_loop``) on the same plant and
  controller: measurement and torque at the same instant, no CAN delay (the paper's idealised loop).

``run_point`` is a plain top-level function of picklable values, so a process pool and a Dask worker
run it unchanged; results come back as values (summary dict, optional series).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from hilctl.analysis.summary import summarize
from hilctl.analysis.truth import with_truth
from hilctl.campaign.series import Series, from_closed_loop, from_log
from hilctl.config.loader import LoadedProfile
from hilctl.config.profile import LOCKSTEP_OVERRIDES
from hilctl.config.validate import check_profile
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.daemon.deployment import RunOptions, run_deployment
from hilctl.recorder.reader import read_log
from hilctl_sim.closed_loop import Scenario, run_closed_loop
from hilctl_sim.link import virtual_arm_config

Reading = Literal["sampled", "continuous"]

#: the summary metrics that depend on simulated time only (no wall clock): a sweep's table columns
SIM_TIME_METRICS = (
    "cycles",
    "duration_s",
    "exit_code",
    "rmse_rad",
    "steady_rmse_rad",
    "max_abs_error_rad",
    "max_abs_torque_nm",
    "max_abs_applied_torque_nm",
    "time_at_limit_s",
    "nn_norm_final",
    "velocity_error_rmse_rad_s",
    "records_dropped",
)


@dataclass(frozen=True)
class Point:
    """What to run; ``key`` is unique in its campaign and names the point's MCAP."""

    key: str
    profile: str
    overrides: tuple[str, ...] = ()
    reading: Reading = "sampled"
    # seconds left out of the steady_* metrics (analyze --settle)
    settle_s: float = 2.0
    # return the time series too (reproduce's figures); a sweep keeps only the numbers
    keep_series: bool = False


@dataclass
class PointResult:
    key: str
    summary: dict[str, Any]
    series: Series | None = None
    sim_s: float = 0.0
    wall_s: float = 0.0


def load_point(point: Point, out_dir: Path) -> LoadedProfile:
    """The point's resolved profile: lock-step, logging into ``out_dir``; refused as ``validate`` would."""
    overrides = (*point.overrides, *LOCKSTEP_OVERRIDES, f"recorder.out_dir={out_dir}")
    loaded, _ = check_profile(point.profile, overrides)
    return loaded


def content_hash(loaded: LoadedProfile, reading: Reading) -> str:
    """Identity of what a point computes: the resolved profile without where it logs, and the reading."""
    data = loaded.profile.model_dump(mode="json")
    data["recorder"].pop("out_dir", None)
    text = json.dumps({"profile": data, "reading": reading}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def run_point(point: Point, out_dir: str) -> PointResult:
    """Run one point to its end and summarise it (an error propagates to the caller as is)."""
    loaded = load_point(point, Path(out_dir))
    t0 = time.perf_counter()
    if point.reading == "continuous":
        summary, series = _continuous(loaded, point.settle_s)
    else:
        summary, series = _sampled(loaded, point)
    return PointResult(
        key=point.key,
        summary=summary,
        series=series if point.keep_series else None,
        sim_s=float(summary.get("duration_s") or 0.0),
        wall_s=time.perf_counter() - t0,
    )


def _sampled(loaded: LoadedProfile, point: Point) -> tuple[dict[str, Any], Series]:
    outcome = run_deployment(loaded, RunOptions(deployment_id=point.key))
    log = with_truth(read_log(outcome.summary["segments"]))
    summary = {**outcome.summary, **summarize(log, settle_s=point.settle_s)}
    summary.update(exit_code=outcome.exit_code, reading="sampled")
    return summary, from_log(log, loaded.profile.arm.torque_limits_nm)


def _continuous(loaded: LoadedProfile, settle_s: float) -> tuple[dict[str, Any], Series]:
    """The same plant and controller in the harness: what the paper's Simulink loop computes."""
    p = loaded.profile
    arm = virtual_arm_config(p)
    scenario = Scenario(
        mass_scale=arm.mass_scale,
        length_scale=arm.length_scale,
        saturation_nm=p.arm.torque_limits_nm,
        disturbance=arm.disturbance,
        sensor_noise_std_rad=arm.drive.encoder_noise_rad,
        rate_hz=p.deployment.rate_hz,
        duration_s=p.deployment.duration_s,
        q0=arm.q0_rad,
        physics_dt_s=arm.timestep_s,
        seed=arm.seed,
    )
    controller = build_controller(
        p.controller, TwoLinkModel(p.nominal_params()), p.trajectory.sinusoid(), p.deployment.period_s, p.filter
    )
    result = run_closed_loop(controller, scenario, nominal=arm.true_model.params())
    m = result.metrics(settle_s)
    series = from_closed_loop(result)
    summary: dict[str, Any] = {
        "reading": "continuous",
        "profile": loaded.name,
        "controller": p.controller.kind,
        "cycles": len(result.t),
        "duration_s": len(result.t) / p.deployment.rate_hz,
        "rate_hz": p.deployment.rate_hz,
        "steady_rmse_rad": m.rmse_after_settle_rad,
        "max_abs_error_rad": m.max_abs_error_rad,
        "max_abs_torque_nm": m.max_abs_tau_cmd_nm,
        "max_abs_applied_torque_nm": m.max_abs_tau_applied_nm,
        "nn_norm_final": float(result.nn_norm[-1]) if len(result.nn_norm) else None,
        "exit_code": 3 if m.diverged else 0,
        "exit_reason": f"diverged at {m.diverged_at_s} s" if m.diverged else "finished",
    }
    return summary, series
