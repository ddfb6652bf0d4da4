"""Profiles that pass the schema but could never run are refused early, by one rule the runtime shares."""

from __future__ import annotations

import time

import pytest

from hilctl.config.loader import load_profile
from hilctl.config.validate import CYCLE_COST_BUDGET, SUBSTEP_COST_S, validate
from hilctl.control.eso_rbf import cycle_substeps
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams, KalmanParams
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ProfileError


@pytest.mark.parametrize("k2", ["1e5", "9e5"])
def test_a_stiff_chi_is_refused_by_its_cost(k2: str) -> None:
    loaded = load_profile("sim-nominal", [f"controller.K2=[{k2}, {k2}]"])
    t0 = time.perf_counter()
    report = validate(loaded)
    assert time.perf_counter() - t0 < 5.0
    costly = [e for e in report.errors if e.path == "controller.K2"]
    assert costly and "sub-steps per cycle" in costly[0].message
    n = cycle_substeps(loaded.profile.controller, 1e-3)  # type: ignore[arg-type]
    assert n * SUBSTEP_COST_S["compiled"] > CYCLE_COST_BUDGET * 1e-3


def test_validate_counts_the_sub_steps_the_runtime_takes() -> None:
    params = EsoRbfParams(K2=(1e4, 1e4), core="reference")
    controller = build_controller(params, TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams(enabled=False))
    q = Sinusoid()(0.0)[0]
    controller.reset(0.0, q)
    controller.advance(controller.compute(0.0, q), 1e-3)
    n = cycle_substeps(params, 1e-3)
    # chi's rate K1 alpha + K2 sets the count here, not the observer's poles
    assert n > 1 and controller._nsub == n


def test_an_absurd_gain_is_refused_by_its_magnitude() -> None:
    with pytest.raises(ProfileError, match="controller.K2.0: magnitude above"):
        load_profile("sim-nominal", ["controller.K2=[4294967296, 4294967296]"])


def test_feasibility_of_a_week_long_slow_trajectory_is_bounded_in_time() -> None:
    loaded = load_profile("sim-nominal", ["deployment.duration_s=604800", "trajectory.omega_rad_s=[1e-5, 1e-5]"])
    t0 = time.perf_counter()
    validate(loaded)
    assert time.perf_counter() - t0 < 20.0


def test_a_run_shorter_than_one_period_is_refused_naming_the_field() -> None:
    with pytest.raises(ProfileError, match=r"duration_s: 0.0004 s is under one period at 1000 Hz"):
        load_profile("sim-nominal", ["deployment.duration_s=0.0004"])
