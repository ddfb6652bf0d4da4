"""The continuous reading against an independent reference of the paper's equations (SPEC section 2)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hilctl.control.eso_rbf import EsoRbfController
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams, KalmanParams, PidParams
from hilctl.control.pid import PidController
from hilctl.control.trajectory import Sinusoid
from hilctl_sim.closed_loop import ClosedLoopResult, Scenario
from hilctl_sim.continuous import NotContinuous, run_continuous

OFF = KalmanParams(enabled=False)


def reference_module() -> Any:
    """tests/sim/paper_reference.py (not a package: the suite imports in importlib mode)."""
    spec = importlib.util.spec_from_file_location("paper_reference", Path(__file__).with_name("paper_reference.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


PaperLoop = reference_module().PaperLoop
WINDOWS = ((0.0, 0.5), (0.5, 2.0))


def _continuous(init: str, duration_s: float, step_s: float = 0.5e-3) -> ClosedLoopResult:
    ctrl = EsoRbfController(EsoRbfParams(observer_init=init, core="reference"), TwoLinkModel(), Sinusoid(), 1e-3, OFF)
    return run_continuous(ctrl, Scenario(duration_s=duration_s), step_s=step_s)


def _window_metrics(t: np.ndarray, e: np.ndarray, tau: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
    out = []
    for lo, hi in WINDOWS:
        sel = (t >= lo - 1e-9) & (t < hi - 1e-9)
        cost = np.sqrt(0.5 * (e[sel] ** 2).sum(axis=1)).mean()
        rms_v = np.sqrt((v[sel] ** 2).mean(axis=0))
        out.append(np.concatenate([np.abs(e[sel]).max(0), np.abs(tau[sel]).max(0), rms_v, [cost]]))
    return out


def test_continuous_reading_matches_the_independent_reference_in_every_window() -> None:
    """Paper-literal start (X-hat(0) = 0, the 100 Nm transient): within 5 % in each window (it is ~1e-12)."""
    ref = PaperLoop("zero").run(2.0)
    ours = _continuous("zero", 2.0)
    theirs = _window_metrics(ref["t"], ref["e"], ref["tau"], ref["v"])
    mine = _window_metrics(ours.t, ours.e, ours.tau_cmd, ours.vel_est_error)
    for (lo, hi), a, b in zip(WINDOWS, mine, theirs):
        np.testing.assert_allclose(a, b, rtol=0.05, err_msg=f"window {lo}-{hi}")
    assert np.abs(ours.tau_cmd).max() > 80.0  # the as-written transient is there, not smoothed away


def test_halving_the_step_moves_no_window_metric_by_one_percent() -> None:
    coarse, fine = _continuous("first-measurement", 1.0), _continuous("first-measurement", 1.0, 0.25e-3)
    for a, b in zip(
        _window_metrics(coarse.t, coarse.e, coarse.tau_cmd, coarse.vel_est_error),
        _window_metrics(fine.t, fine.e, fine.tau_cmd, fine.vel_est_error),
    ):
        np.testing.assert_allclose(a, b, rtol=0.01)


def test_sampled_controllers_have_no_continuous_reading() -> None:
    pid = PidController(PidParams(), TwoLinkModel(), Sinusoid(), 1e-3, OFF)
    with pytest.raises(NotContinuous, match="sampled controller"):
        run_continuous(pid, Scenario(duration_s=0.01))
    kalman = EsoRbfController(EsoRbfParams(core="reference"), TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams())
    with pytest.raises(NotContinuous, match="Kalman"):
        run_continuous(kalman, Scenario(duration_s=0.01))
