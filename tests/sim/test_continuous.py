"""The continuous reading against an independent reference of the paper's equations (SPEC section 2)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hilctl.config.plant import GaussianTorqueNoise
from hilctl.control.eso_rbf import EsoRbfController
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams, KalmanParams, PidParams, RobustAdaptiveParams
from hilctl.control.pid import PidController
from hilctl.control.robust_adaptive import RobustAdaptiveController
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


NON_IDEAL = Scenario(
    duration_s=0.6,
    mass_scale=1.5,
    length_scale=1.5,
    saturation_nm=40.0,
    disturbance=GaussianTorqueNoise(mean_nm=5.0, variance_nm2=5.0, start_s=0.2, sign="subtract"),
)


@pytest.mark.parametrize("scenario", [Scenario(duration_s=0.6), NON_IDEAL], ids=["nominal", "non-ideal"])
@pytest.mark.parametrize(
    ("kind", "init"),
    [("eso-rbf", "zero"), ("eso-rbf", "first-measurement"), ("eso-rbf-iota0", "zero"), ("robust", "first-measurement")],
)
def test_the_compiled_kernel_equals_the_pure_python_loop(scenario: Scenario, kind: str, init: str) -> None:
    """The numba kernel against compute() + MuJoCo at every stage: the same rows to round-off.

    Saturation, the disturbance's draws and sign, the ESO projection and the NN projection (the
    paper-literal start drives both) are all on the path. The robust stand-in's tanh(s / 0.002)
    amplifies a 1e-15 change of its start to 1e-6 after its zero-start transient (the pure-Python
    loop does that to itself), so it is held from the first measurement.
    """

    def ctrl() -> EsoRbfController | RobustAdaptiveController:
        if kind.startswith("eso-rbf"):  # iota = 0: the NN bound is 0, its projection decides at every stage
            iota = (0.0, 0.0) if kind.endswith("iota0") else (0.5, 0.5)
            eso = EsoRbfParams(observer_init=init, core="reference", iota=iota)
            return EsoRbfController(eso, TwoLinkModel(), Sinusoid(), 1e-3, OFF)
        params = RobustAdaptiveParams(observer_init=init, core="reference")
        return RobustAdaptiveController(params, TwoLinkModel(), Sinusoid(), 1e-3, OFF)

    python, kernel = run_continuous(ctrl(), scenario, compiled=False), run_continuous(ctrl(), scenario)
    assert len(kernel.t) == len(python.t) == 600 and not kernel.diverged
    names = ["q", "q_d", "e", "vel_est_error", "tau_cmd", "tau_applied", "nn_norm", "chi"]
    if kind.endswith("iota0"):
        # the projection holds sigma^T W at 0 (the torques agree), but W's part across sigma is
        # made by the sign of a ~1e-17 sigma^T W at each stage: ||W|| then differs by 1e-3 between
        # the two, as the pure-Python loop does against itself for a 1e-15 change of q(0)
        names.remove("nn_norm")
    for name in names:
        a, b = getattr(python, name), getattr(kernel, name)
        np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-11 * max(1.0, float(np.abs(a).max())), err_msg=name)
    if scenario.saturation_nm is not None:
        assert np.abs(kernel.tau_applied).max() <= 40.0 < np.abs(kernel.tau_cmd).max()


def test_sampled_controllers_have_no_continuous_reading() -> None:
    pid = PidController(PidParams(), TwoLinkModel(), Sinusoid(), 1e-3, OFF)
    with pytest.raises(NotContinuous, match="sampled controller"):
        run_continuous(pid, Scenario(duration_s=0.01))
    kalman = EsoRbfController(EsoRbfParams(core="reference"), TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams())
    with pytest.raises(NotContinuous, match="Kalman"):
        run_continuous(kalman, Scenario(duration_s=0.01))
