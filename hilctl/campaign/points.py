"""One point of a campaign, run in whichever process or worker picks it up.

A point is a profile plus ``--set`` overrides and a reading:

- ``sampled``: a lock-step deployment through the whole stack (driver, CAN codec, virtual arm, host
  watchdogs, recorder), its own MCAP in the campaign's folder; the torque computed at a SYNC acts one
  period later, as on the bus.
- ``zoh``: zero-order hold, the closed-loop harness (``hilctl_sim.closed_loop``) at the profile's
  rate: measure, compute, hold the torque over the sample, no CAN delay.
- ``continuous``: the paper's loop (``hilctl_sim.continuous``): the controller evaluated inside the
  plant's ODE at every RK4 stage (0.5 ms), no sample at all. A sampled controller or filter (PID,
  the Kalman front end, sensor noise) has none: the point says so (``applicable: false``).

Every sampled point is checked for a measurement that was not the arm's: a drive's sensor-range
fault (EMCY 0x7300) or measured q departing from the simulation's truth by far more than the
encoder's grid; ``measurement_valid`` and ``measurement_invalid_reason`` say so.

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

import numpy as np

from hilctl.analysis.summary import summarize
from hilctl.analysis.truth import with_truth
from hilctl.campaign.log_modes import LogMode, decimation_factor
from hilctl.campaign.series import Series, from_closed_loop, from_log
from hilctl.config.loader import LoadedProfile, load_profile
from hilctl.config.profile import LOCKSTEP_OVERRIDES
from hilctl.config.validate import check_profile
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.daemon.deployment import RunOptions, run_deployment
from hilctl.recorder.decimate import decimate_log
from hilctl.recorder.reader import RunLog, read_log
from hilctl_sim.closed_loop import Scenario, run_closed_loop
from hilctl_sim.continuous import NotContinuous, run_continuous
from hilctl_sim.link import virtual_arm_config

Reading = Literal["sampled", "zoh", "continuous"]
#: 0x7300 "sensor out of range" (the drives' EMCY code; the host logs a drive_fault event with it)
SENSOR_RANGE_EMCY = 0x7300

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
    # what the sampled point's MCAP keeps once its metrics (always from every cycle) are taken:
    # "decimated" rewrites it at DECIMATED_RATE_HZ, "none" deletes it (--log)
    log: LogMode = "full"


@dataclass
class PointResult:
    key: str
    summary: dict[str, Any]
    series: Series | None = None  # None: kept only on request, or the reading does not apply
    sim_s: float = 0.0
    wall_s: float = 0.0


def load_point(point: Point, out_dir: Path, check: bool = True) -> LoadedProfile:
    """The point's resolved profile: lock-step, logging into ``out_dir`` from a writer thread;
    refused as ``validate`` would (``check=False``: schema errors only, for a plan's hashing of
    shipped cases; the point validates again where it runs)."""
    # the writer as a thread of the worker: a point starts no process of its own
    overrides = (*point.overrides, *LOCKSTEP_OVERRIDES, f"recorder.out_dir={out_dir}", "recorder.writer=thread")
    return check_profile(point.profile, overrides)[0] if check else load_profile(point.profile, overrides)


def content_hash(loaded: LoadedProfile, reading: Reading) -> str:
    """Identity of what a point computes: the resolved profile without where it logs, and the reading."""
    data = loaded.profile.model_dump(mode="json")
    data["recorder"].pop("out_dir", None)
    text = json.dumps({"profile": data, "reading": reading}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def run_point(point: Point, out_dir: str) -> PointResult:
    """Run one point to its end and summarise it (an error propagates to the caller as is).

    A point only runs when it has no result yet: whatever an interrupted run of it left goes first.
    """
    clear_unfinished(point, Path(out_dir))
    loaded = load_point(point, Path(out_dir))
    t0 = time.perf_counter()
    if point.reading != "sampled":
        summary, series = _harness(loaded, point.settle_s, point.reading)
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
    noise = virtual_arm_config(loaded.profile).drive.encoder_noise_rad
    reason = measurement_invalid(log, noise)
    summary.update(measurement_valid=reason is None, measurement_invalid_reason=reason)
    series = from_log(log, loaded.profile.arm.torque_limits_nm)
    if point.log == "none":  # metrics only: nobody will read this point's log
        for path in log.paths:
            path.unlink(missing_ok=True)
        summary["log"] = None
    elif point.log == "decimated":
        every = decimation_factor(loaded.profile.deployment.rate_hz)
        summary["log"] = str(decimate_log(log.paths, every))
        summary["segments"] = [summary["log"]]  # the others are gone
        summary["log_decimation"] = every
    return summary, series


def is_done(point: Point, out_dir: Path, record: Path) -> bool:
    """Whether ``point`` needs no run: its result ``record`` is saved and, where its ``log`` mode
    asks for an MCAP, the log the record names is there (a point finished with ``--log none`` is
    run again when a later resume asks for a log)."""
    if not record.is_file():
        return False
    if point.reading != "sampled" or point.log == "none":
        return True
    log = json.loads(record.read_text(encoding="utf-8")).get("log")
    return bool(log) and (out_dir / Path(log).name).is_file()


def clear_unfinished(point: Point, out_dir: Path) -> None:
    """Remove what an interrupted run of ``point`` left (its MCAP, segments, truth file): a rerun
    writes them afresh, and a deployment refuses to overwrite a log of the same id."""
    for pattern in (f"{point.key}.mcap", f"{point.key}-[0-9][0-9][0-9].mcap", f"{point.key}.truth.npz"):
        for path in out_dir.glob(pattern):
            path.unlink(missing_ok=True)


def measurement_invalid(log: RunLog, noise_std_rad: float) -> str | None:
    """Why the controller did not see the arm's position, or None when it did.

    A drive's sensor-range fault (a ``drive_fault`` event with code 0x7300), or measured q off the
    truth by more than 1 mrad plus ten times the sensor noise (the encoder's grid is 1 urad).
    """
    for ev in log.events:
        if "drive_fault" not in (ev.get("kind"), ev.get("check"), ev.get("event")):
            continue
        code = ev.get("code")
        if isinstance(code, str):
            code = int(code, 0) if code.strip().lower().startswith("0x") else None
        text = " ".join(str(ev.get(k, "")) for k in ("detail", "cause", "message"))
        # the host's watchdog names the EMCY: "node 2 reported sensor" (hilctl_drivers.supervision)
        if code == SENSOR_RANGE_EMCY or "reported sensor" in text or "0x7300" in text:
            return f"drive sensor out of range (EMCY 0x7300) at t = {ev.get('t_s', '?')} s: {text.strip()}"
    c = log.cycles
    if len(c) and np.isfinite(c["q_true"]).any():
        off = np.abs(np.asarray(c["q"], dtype=float) - np.asarray(c["q_true"], dtype=float))
        limit = 1e-3 + 10.0 * noise_std_rad
        bad = np.nanmax(off, axis=1) > limit
        if bad.any():
            first = int(np.argmax(bad))
            share = float(bad.mean())
            return (
                f"measured q departs from the truth by up to {float(np.nanmax(off)):.3g} rad (> {limit:.3g}) "
                f"from t = {float(c['t_s'][first]):.3g} s, {share:.1%} of the cycles"
            )
    return None


def _harness(loaded: LoadedProfile, settle_s: float, reading: Reading) -> tuple[dict[str, Any], Series | None]:
    """The same plant and controller in the zero-order-hold harness or as one ODE (continuous)."""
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
    model, trajectory = TwoLinkModel(p.nominal_params()), p.trajectory.sinusoid()
    if reading == "zoh":
        controller = build_controller(p.controller, model, trajectory, p.deployment.period_s, p.filter)
        result = run_closed_loop(controller, scenario, nominal=arm.true_model.params())
    else:
        reference = p.controller.model_copy(update={"core": "reference"})
        controller = build_controller(reference, model, trajectory, p.deployment.period_s, p.filter)
        try:
            if scenario.sensor_noise_std_rad:
                raise NotContinuous("sensor noise is drawn per sample: no continuous reading")
            result = run_continuous(controller, scenario, nominal=arm.true_model.params())
        except NotContinuous as exc:
            why = f"not applicable: {exc}"
            return {"reading": reading, "applicable": False, "exit_reason": why, "duration_s": 0.0}, None
    m = result.metrics(settle_s)
    series = from_closed_loop(result)
    summary: dict[str, Any] = {
        "reading": reading,
        "applicable": True,
        "measurement_valid": True,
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
