"""The compiled core against the pure-Python reference: equal states, torque and telemetry over long
closed loops of every scenario, its options, its contract, and compilation outside the loop."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import fields
from typing import Any

import numpy as np
import pytest

from hilctl.config.plant import PAPER_TORQUE_NOISE
from hilctl.control.base import Controller, ControlTelemetry, Vec
from hilctl.control.compiled import (
    CompiledEsoRbfController,
    CompiledPidController,
    CompiledRobustAdaptiveController,
    warm_up,
)
from hilctl.control.compiled import kernels as K
from hilctl.control.eso_rbf import EsoRbfController
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import (
    EsoRbfParams,
    KalmanParams,
    PidParams,
    RobustAdaptiveParams,
)
from hilctl.control.pid import PidController
from hilctl.control.registry import ControllerParams
from hilctl.control.robust_adaptive import RobustAdaptiveController
from hilctl.control.trajectory import Sinusoid
from hilctl_sim.closed_loop import Scenario, run_closed_loop

TOL = 1e-12
OFF, ON = KalmanParams(enabled=False), KalmanParams()
PAPER_REF = Sinusoid()
EXPERIMENT_REF = Sinusoid(phase_rad=(0.0, 0.0), offset_rad=(1.5, 0.0))
EXPERIMENT: dict[str, Any] = {"rate_hz": 100.0, "q0": (1.5, 0.0), "sensor_noise_std_rad": 1e-3, "saturation_nm": 40.0}
NON_IDEAL: dict[str, Any] = {"saturation_nm": 40.0, "disturbance": PAPER_TORQUE_NOISE}


def states(ctrl: Controller) -> Vec:
    """Every integrated state of a controller, reference or compiled, in one layout."""
    if isinstance(ctrl, EsoRbfController):
        kf = ctrl.kf
        return np.concatenate([ctrl.x1, ctrl.x2, ctrl.x3, ctrl.chi, kf._pos, kf._vel, ctrl.W.ravel()])
    if isinstance(ctrl, CompiledEsoRbfController):
        x = ctrl.x
        return np.concatenate([x[K.X_X1], x[K.X_X2], x[K.X_X3], x[K.X_CHI], x[K.K_POS], x[K.K_VEL], ctrl.W.ravel()])
    if isinstance(ctrl, RobustAdaptiveController):
        return np.concatenate(
            [ctrl.x1, ctrl.x2, ctrl.x3, ctrl.theta, [ctrl.beta_hat], ctrl.z, ctrl.kf._pos, ctrl.kf._vel]
        )
    if isinstance(ctrl, CompiledRobustAdaptiveController):
        return np.concatenate([ctrl.y, ctrl.x[K.K_POS], ctrl.x[K.K_VEL]])
    if isinstance(ctrl, PidController):
        return np.concatenate([ctrl.integral, ctrl.kf._pos, ctrl.kf._vel])
    assert isinstance(ctrl, CompiledPidController)
    return np.concatenate([ctrl.x[K.X_INT], ctrl.x[K.K_POS], ctrl.x[K.K_VEL]])


def _telemetry_vector(tel: ControlTelemetry) -> Vec:
    return np.concatenate([np.ravel(getattr(tel, f.name)) for f in fields(tel)])


class Twin(Controller):
    """Reference and compiled side by side on the same measurements; the loop gets the reference's
    torque, and every sample records the largest difference of torque, telemetry and states."""

    def __init__(self, ref: Controller, comp: Controller) -> None:
        self.ref, self.comp = ref, comp
        self.label = ref.label
        self.dev = {"tau": 0.0, "telemetry": 0.0, "states": 0.0}
        self.samples = 0

    @property
    def n(self) -> int:
        return self.ref.n

    def _note(self, key: str, a: Vec, b: Vec) -> None:
        self.dev[key] = max(self.dev[key], float(np.abs(a - b).max()))

    def reset(self, t: float, q: Vec) -> None:
        self.ref.reset(t, q)
        self.comp.reset(t, q)

    def compute(self, t: float, q: Vec) -> Vec:
        tau = self.ref.compute(t, q)
        self._note("tau", tau, self.comp.compute(t, q))
        return tau

    def advance(self, tau_applied: Vec, dt: float) -> None:
        self.ref.advance(tau_applied, dt)
        self.comp.advance(tau_applied, dt)
        self._note("states", states(self.ref), states(self.comp))
        self.samples += 1

    def telemetry(self) -> ControlTelemetry:
        tel = self.ref.telemetry()
        self._note("telemetry", _telemetry_vector(tel), _telemetry_vector(self.comp.telemetry()))
        return tel


def twin_run(
    params: ControllerParams, scenario: Scenario, ref: Sinusoid = PAPER_REF, kalman: KalmanParams = OFF
) -> Twin:
    def build(core: str) -> Controller:
        return build_controller(
            params.model_copy(update={"core": core}), TwoLinkModel(), ref, 1.0 / scenario.rate_hz, kalman
        )

    twin = Twin(build("reference"), build("compiled"))
    result = run_closed_loop(twin, scenario)
    assert twin.samples == len(result.t) > 0
    return twin


SCENARIOS: dict[str, tuple[ControllerParams, Scenario, Sinusoid, KalmanParams]] = {
    "eso-rbf nominal": (EsoRbfParams(), Scenario(duration_s=20.0), PAPER_REF, OFF),
    "eso-rbf observer_init zero": (EsoRbfParams(observer_init="zero"), Scenario(duration_s=20.0), PAPER_REF, OFF),
    "eso-rbf non-ideal m, l x1.5": (
        EsoRbfParams(b_f=200.0),
        Scenario(duration_s=20.0, mass_scale=1.5, length_scale=1.5, **NON_IDEAL),
        PAPER_REF,
        OFF,
    ),
    "eso-rbf masses-only x1.5": (
        EsoRbfParams(b_f=200.0),
        Scenario(duration_s=20.0, mass_scale=1.5, **NON_IDEAL),
        PAPER_REF,
        OFF,
    ),
    "eso-rbf + KF, sensor noise": (EsoRbfParams(), Scenario(duration_s=20.0, sensor_noise_std_rad=1e-3), PAPER_REF, ON),
    "eso-rbf + KF, 100 Hz l=200 (sub-steps)": (
        EsoRbfParams(l=200.0),
        Scenario(duration_s=60.0, **EXPERIMENT),
        EXPERIMENT_REF,
        ON,
    ),
    "robust-adaptive nominal": (RobustAdaptiveParams(), Scenario(duration_s=20.0), PAPER_REF, OFF),
    "robust-adaptive non-ideal m, l x1.5": (
        RobustAdaptiveParams(b_f=200.0),
        Scenario(duration_s=20.0, mass_scale=1.5, length_scale=1.5, **NON_IDEAL),
        PAPER_REF,
        OFF,
    ),
    "pid + KF 100 Hz": (PidParams(), Scenario(duration_s=200.0, **EXPERIMENT), EXPERIMENT_REF, ON),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_compiled_equals_reference_over_long_closed_loops(name: str) -> None:
    params, scenario, ref, kalman = SCENARIOS[name]
    twin = twin_run(params, scenario, ref, kalman)
    assert twin.samples == round(scenario.duration_s * scenario.rate_hz)  # none diverged
    assert max(twin.dev.values()) <= TOL, twin.dev


VARIANTS: dict[str, ControllerParams] = {
    "x1dot velocity error": EsoRbfParams(velocity_error="x1dot"),
    "rescale, no projection": EsoRbfParams(eso_rescale=True, eso_projection=False),
    "rbf width, no clip, small bound": EsoRbfParams(rbf_width="width", nn_clip=False, iota=(0.01, 0.01)),
    "gains (6, 11, 6), fixed sub-steps": EsoRbfParams(eso_gains=(6.0, 11.0, 6.0), substeps=3),
    "robust, Kalman velocity, rescale": RobustAdaptiveParams(velocity_source="kalman", eso_rescale=True),
    "pid without gravity": PidParams(gravity_compensation=False),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_compiled_equals_reference_for_each_option(name: str) -> None:
    scenario = Scenario(duration_s=3.0, sensor_noise_std_rad=1e-3, saturation_nm=40.0, q0=(0.3, 0.9))
    twin = twin_run(VARIANTS[name], scenario, kalman=ON)
    assert max(twin.dev.values()) <= TOL, twin.dev


def test_observer_projection_is_exercised_and_equal() -> None:
    """A large start error drives the observer onto its ellipsoid, so the projection branch runs."""
    p = EsoRbfParams(observer_init="zero", l=30.0, b_f=1.0)
    ctrls = [
        build_controller(p.model_copy(update={"core": c}), TwoLinkModel(), PAPER_REF, 1e-3, OFF)
        for c in ("reference", "compiled")
    ]
    twin = Twin(*ctrls)
    twin.reset(0.0, np.array([2.5, -2.0]))
    ref = ctrls[0]
    assert isinstance(ref, EsoRbfController)
    projected = 0
    for k in range(300):
        q = np.array([2.5, -2.0])
        tau = twin.compute(k * 1e-3, q)
        twin.telemetry()
        twin.advance(np.clip(tau, -40, 40), 1e-3)
        projected += sum(ref.eso.level(a, b, c) >= ref.eso.S for a, b, c in zip(ref.x1, ref.x2, ref.x3))
    assert projected > 0
    assert max(twin.dev.values()) <= TOL, twin.dev


def test_independent_closed_loops_match() -> None:
    """Each core in its own loop (own plant): the recorded runs agree, the compiled torque is bounded."""
    scen = Scenario(duration_s=5.0, sensor_noise_std_rad=1e-3, saturation_nm=40.0)
    runs = [
        run_closed_loop(build_controller(EsoRbfParams(core=c), TwoLinkModel(), PAPER_REF, 1e-3, ON), scen)
        for c in ("reference", "compiled")
    ]
    for name in ("q", "tau_cmd", "tau_applied", "nn_norm", "vel_est_error"):
        np.testing.assert_allclose(getattr(runs[1], name), getattr(runs[0], name), rtol=0, atol=1e-10)


def test_factory_picks_the_core() -> None:
    m = TwoLinkModel()
    assert isinstance(build_controller(EsoRbfParams(), m, PAPER_REF, 1e-3, OFF), CompiledEsoRbfController)
    assert isinstance(build_controller(EsoRbfParams(core="reference"), m, PAPER_REF, 1e-3, OFF), EsoRbfController)
    assert isinstance(build_controller(PidParams(), m, PAPER_REF, 1e-3, OFF), CompiledPidController)
    ra = build_controller(RobustAdaptiveParams(), m, PAPER_REF, 1e-3, OFF)
    assert isinstance(ra, CompiledRobustAdaptiveController)
    assert ra.label == "robust-adaptive (stand-in for ref. 38)"
    assert build_controller(PidParams(gravity_compensation=False), m, PAPER_REF, 1e-3, OFF).label == "pid"


def test_compiled_needs_the_two_link_model() -> None:
    class NotTwoLink:
        n = 2

    with pytest.raises(TypeError, match="core='reference'"):
        CompiledPidController(PidParams(), NotTwoLink(), PAPER_REF, 1e-3, OFF)  # type: ignore[arg-type]


def test_buffers_are_reused_and_inputs_of_any_kind_accepted() -> None:
    ctrl = build_controller(EsoRbfParams(), TwoLinkModel(), PAPER_REF, 1e-3, ON)
    ctrl.reset(0, [0.5, 0.5])  # type: ignore[arg-type]
    tau = ctrl.compute(0, [0.5, 0.5])  # type: ignore[arg-type]  # an int time, a list
    tel = ctrl.telemetry()
    ctrl.advance([1, 2], 1e-3)  # type: ignore[arg-type]
    tau2 = ctrl.compute(np.float32(1e-3), np.array([0.5, 0.5], dtype=np.float32))  # type: ignore[arg-type]
    assert tau2 is tau and ctrl.telemetry().xhat.base is tel.xhat.base
    assert tel.xhat.shape == (2, 3) and np.isfinite(tel.xhat).all()


def test_warm_up_reports_and_forbids_compiling_in_the_loop() -> None:
    seconds = warm_up()
    assert seconds > 0 and warm_up(["pid"]) <= seconds
    with pytest.raises(ValueError, match="unknown controller kind"):
        warm_up(["lqr"])
    ctrl = build_controller(PidParams(), TwoLinkModel(), PAPER_REF, 1e-3, OFF)
    assert isinstance(ctrl, CompiledPidController)
    q32: Any = np.zeros(2, dtype=np.float32)
    b = ctrl._slots
    with pytest.raises(TypeError):  # a new signature would compile: refused
        K.pid_compute(0.0, q32, ctrl.p, ctrl.pj, ctrl.kg, ctrl.x, ctrl.s, ctrl.work, ctrl.tau, *vars(b).values())


def _python(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env={**os.environ, **env}, check=True
    )


@pytest.mark.slow
def test_cold_cache_compiles_then_later_processes_load(tmp_path: object) -> None:
    code = "from hilctl.control.compiled import warm_up; print(warm_up(['pid']))"
    cold = float(_python(code, NUMBA_CACHE_DIR=str(tmp_path)).stdout)
    warm = float(_python(code, NUMBA_CACHE_DIR=str(tmp_path)).stdout)
    assert warm < cold


@pytest.mark.slow
def test_no_writable_cache_anywhere_still_works() -> None:
    """A read-only install with no writable cache directory: a warning, then per-process compiles."""
    code = (
        "import warnings; warnings.simplefilter('always')\n"
        "from hilctl.control.compiled import warm_up; print(warm_up(['pid']))"
    )
    out = _python(code, NUMBA_CACHE_DIR="/dev/null/numba", NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator")
    assert float(out.stdout) > 0
    assert "numba cache unavailable" in out.stderr
