"""The paper-literal settings: the disturbance sign, iota = 0 (harness runs, a fraction of a second)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hilctl.campaign.points import Point, run_point
from hilctl.config.plant import GaussianTorqueNoise
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import KalmanParams, PidParams
from hilctl.control.trajectory import Sinusoid
from hilctl_sim.closed_loop import Scenario, run_closed_loop


def _mean_error(sign: str | None) -> np.ndarray:
    dist = None if sign is None else GaussianTorqueNoise(mean_nm=5.0, variance_nm2=0.0, sign=sign)
    ctrl = build_controller(PidParams(), TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams(enabled=False))
    result = run_closed_loop(ctrl, Scenario(duration_s=0.5, q0=(0.0, 1.0), disturbance=dist))
    return np.asarray(result.e[-100:].mean(axis=0))


def test_the_disturbance_sign_pushes_the_arm_the_other_way() -> None:
    free = _mean_error(None)
    added, subtracted = _mean_error("add") - free, _mean_error("subtract") - free
    assert np.all(np.abs(added) > 1e-3)
    assert np.all(np.sign(added) == -np.sign(subtracted))


def test_iota_zero_runs_the_model_based_special_case(tmp_path: Path) -> None:
    """With iota = 0 the NN adds nothing: the adaptation gain no longer changes the run."""
    runs = []
    for gamma in (1, 30):
        overrides = ("controller.iota=[0, 0]", f"controller.gamma={gamma}", "deployment.duration_s=0.3")
        runs.append(run_point(Point(f"iota0-{gamma}", "sim-nominal", overrides, "continuous"), str(tmp_path)))
    assert all(r.summary["exit_code"] == 0 for r in runs)
    assert runs[0].summary["max_abs_torque_nm"] == runs[1].summary["max_abs_torque_nm"]
    assert runs[0].summary["steady_rmse_rad"] == runs[1].summary["steady_rmse_rad"]


def test_the_paper_literal_profiles_run_to_their_end(tmp_path: Path) -> None:
    """Shipped sim-nominal exits 3 with the observer at zero, sim-uncertain at its joint limit: these run through."""
    peaks = {}
    for profile in ("sim-nominal-paper", "sim-uncertain-paper"):
        r = run_point(Point(profile, profile), str(tmp_path))
        assert r.summary["exit_code"] == 0, r.summary["exit_reason"]
        assert r.summary["cycles"] == 20_000
        peaks[profile] = max(r.summary["max_abs_applied_torque_nm"])
    assert peaks["sim-nominal-paper"] > 80.0  # the as-written observer start, applied in full
    assert peaks["sim-uncertain-paper"] <= 40.0  # the saturation the paper keeps
