"""A controller bound to the loop's record buffer writes there what its telemetry says, bit for bit,
and the compiled kernels' fused quiet test holds exactly at the bounds of the region it is given."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilctl.control.base import RECORD_FIELDS, Controller, RecordSlots
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams, KalmanParams, PidParams, RobustAdaptiveParams
from hilctl.control.registry import ControllerParams
from hilctl.control.trajectory import Sinusoid
from hilctl.daemon.loop import CycleRecord
from hilctl.recorder.record import record_buffer

KINDS: list[ControllerParams] = [
    EsoRbfParams(),
    RobustAdaptiveParams(),
    PidParams(),
    EsoRbfParams(core="reference"),
    RobustAdaptiveParams(core="reference"),
    PidParams(core="reference"),
]


def _controller(params: ControllerParams, kalman: bool = True) -> Controller:
    return build_controller(params, TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams(enabled=kalman))


def _slots(quiet: np.ndarray | None = None, prev: np.ndarray | None = None) -> tuple[np.ndarray, RecordSlots]:
    rec = CycleRecord(record_buffer(2))
    q = np.zeros((2, 0)) if quiet is None else quiet
    return rec.buf, RecordSlots(rec.words, rec.at, q, np.zeros(2) if prev is None else prev)


def _expected(ctrl: Controller, q: np.ndarray, tau: np.ndarray) -> dict[str, list[float]]:
    tel = ctrl.telemetry()
    return {
        "q": q.tolist(),
        "q_filt": tel.q_filt.tolist(),
        "xhat": tel.xhat.ravel().tolist(),  # joint-major
        "q_d": tel.q_d.tolist(),
        "qdot_d": tel.qdot_d.tolist(),
        "e": tel.e.tolist(),
        "r": tel.r.tolist(),
        "chi": tel.chi.tolist(),
        "tau_cmd": tau.tolist(),
        "nn_norm": [tel.nn_norm],
    }


@pytest.mark.parametrize("params", KINDS, ids=lambda p: f"{p.kind}-{p.core}")
def test_the_bound_record_holds_the_telemetry_bit_for_bit(params: ControllerParams) -> None:
    ctrl = _controller(params)
    buf, slots = _slots()
    recorded = ctrl.bind_record(slots)
    rng = np.random.default_rng(3)
    q = np.array([0.1, -0.2])
    ctrl.reset(0.0, q)
    for k in range(300):
        q = q + rng.normal(0.0, 1e-3, 2)
        tau, quiet = recorded(k * 1e-3, q)
        assert quiet is False  # an empty quiet region proves nothing
        want = _expected(ctrl, q, tau)
        for name in RECORD_FIELDS:
            assert np.ravel(buf[name]).tolist() == want[name], (k, name)
        ctrl.advance(np.clip(tau, -40, 40), 1e-3)
    untouched = [f for f in buf.dtype.names or () if f not in RECORD_FIELDS and f.startswith(("tau_app", "q_true"))]
    assert all(np.isnan(buf[f]).all() for f in untouched)


@pytest.mark.parametrize("params", KINDS[:3], ids=lambda p: p.kind)
def test_the_compiled_record_is_the_default_bindings_record(params: ControllerParams) -> None:
    ctrl = _controller(params, kalman=False)
    kernel_buf, kernel_slots = _slots()
    copy_buf, copy_slots = _slots()
    in_kernel, copying = ctrl.bind_record(kernel_slots), Controller.bind_record(ctrl, copy_slots)
    ctrl.reset(0.0, np.array([0.3, 0.4]))
    for k in range(50):
        q = np.array([0.3 + 1e-3 * k, 0.4 - 2e-3 * k])
        tau, _ = in_kernel(k * 1e-3, q)
        copying(k * 1e-3, q)  # compute changes no state: the same numbers again
        assert kernel_buf.tobytes() == copy_buf.tobytes()
        ctrl.advance(tau, 1e-3)


def test_the_fused_quiet_test_holds_exactly_at_each_bound() -> None:
    ctrl = _controller(EsoRbfParams())
    n, q, t = 2, np.array([0.2, -0.1]), 0.25
    ctrl.reset(0.0, q)
    ctrl.advance(ctrl.compute(0.0, q), t)  # states away from their start
    prev = np.array([0.5, -0.7])
    tau = ctrl.compute(t, q).copy()
    tel = ctrl.telemetry()
    x = np.concatenate([q, tel.qdot_est, tel.e, tau, tau - prev])
    bounds = np.array([x, x])  # every input exactly on both bounds: quiet
    _, slots = _slots(bounds, prev)
    recorded = ctrl.bind_record(slots)
    assert recorded(t, q)[1] is True
    for k in range(5 * n):
        for side, away in ((0, math.inf), (1, -math.inf)):
            bounds[side, k] = np.nextafter(x[k], away)  # one bound one ulp past its input: not quiet
            assert recorded(t, q)[1] is False, (k, side)
            bounds[side, k] = x[k]
    assert recorded(t, q)[1] is True
    slots4 = RecordSlots(slots.words, slots.at, np.ascontiguousarray(bounds[:, : 4 * n]), prev)
    assert ctrl.bind_record(slots4)(t, q)[1] is True  # no slew bounded: tau - prev is not looked at
    prev[0] += 1.0  # the region's prev is read live
    assert ctrl.bind_record(slots)(t, q)[1] is False
    prev[0] -= 1.0
    assert recorded(t, q)[1] is True
    assert recorded(t, np.array([np.nan, -0.1]))[1] is False
    odd = RecordSlots(slots.words, slots.at, np.zeros((2, 3 * n)), prev)
    assert ctrl.bind_record(odd)(t, q)[1] is False  # a region of another shape proves nothing


def test_bind_record_refuses_slots_the_kernel_cannot_take() -> None:
    ctrl = _controller(PidParams())
    _, good = _slots()
    ro = good.words.copy()
    ro.flags.writeable = False
    with pytest.raises(TypeError, match="writable"):
        ctrl.bind_record(RecordSlots(ro, good.at, good.quiet, good.prev))
    with pytest.raises(TypeError, match="int64 at"):
        ctrl.bind_record(RecordSlots(good.words, good.at.astype(np.int32), good.quiet, good.prev))
    with pytest.raises(ValueError, match="prev values"):
        ctrl.bind_record(RecordSlots(good.words, good.at, good.quiet, np.zeros(3)))
    with pytest.raises(ValueError, match="outside the record"):
        ctrl.bind_record(RecordSlots(good.words[:10], good.at, good.quiet, good.prev))
    with pytest.raises(ValueError, match=r"\(2, m\)"):
        ctrl.bind_record(RecordSlots(good.words, good.at, np.zeros((3, 8)), good.prev))
