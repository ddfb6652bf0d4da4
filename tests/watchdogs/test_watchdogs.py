"""Every host watchdog check fires on its condition and honours off / warn / clamp / trip; the
torque returned never exceeds tau_N, whatever comes in (hypothesis, NaN and inf included)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilctl.checks import Check
from hilctl.config.profile import JointConfig, WatchdogsConfig
from hilctl.watchdogs import Verdict, Watchdogs
from hilctl_drivers.base import DriveState, JointSample
from hilctl_drivers.supervision import CommLoss, CommRestored, DriveFault, FaultCleared, SeqGap

PERIOD = 0.001
JOINTS = (
    JointConfig(
        name="a", node_id=1, torque_limit_nm=40, position_min_rad=-1, position_max_rad=1, velocity_limit_rad_s=2
    ),
    JointConfig(
        name="b", node_id=2, torque_limit_nm=10, position_min_rad=-2, position_max_rad=2, velocity_limit_rad_s=3
    ),
)
Z = np.zeros(2)


def dogs(**sections: dict[str, Any]) -> Watchdogs:
    """Watchdogs with every check off except the given sections."""
    off: dict[str, Any] = {k: {"policy": "off"} for k in WatchdogsConfig.model_fields if k != "non_finite"}
    off.update(sections)
    return Watchdogs(WatchdogsConfig.model_validate(off), JOINTS, PERIOD)


def sample(
    events: tuple[object, ...] = (),
    states: tuple[DriveState, ...] = (DriveState.ENABLED,) * 2,
) -> JointSample:
    return JointSample(
        t_ns=0, seq=0, q_rad=Z, qdot_rad_s=Z, tau_nm=Z, states=states, fresh=np.ones(2, dtype=bool), events=list(events)
    )


def run(
    w: Watchdogs,
    q: Any = Z,
    qdot: Any = Z,
    e: Any = Z,
    tau: Any = Z,
    events: tuple[object, ...] = (),
    states: tuple[DriveState, ...] = (DriveState.ENABLED,) * 2,
    overruns: int = 0,
) -> Verdict:
    return w.check(
        q=np.asarray(q, float),
        tau_cmd=np.asarray(tau, float),
        qdot_est=np.asarray(qdot, float),
        error=np.asarray(e, float),
        sample=sample(events, states),
        overruns_in_a_row=overruns,
    )


def test_config_has_one_entry_per_check() -> None:
    assert set(WatchdogsConfig.model_fields) == {c.key for c in Check}


def test_quiet_cycle_passes_torque_through() -> None:
    w = Watchdogs(WatchdogsConfig(), JOINTS, PERIOD)
    v = run(w, tau=[1.0, -2.0])
    assert v.flags == Check(0) and v.trip is None
    assert v.tau_nm.tolist() == [1.0, -2.0]


@pytest.mark.parametrize("policy", ["off", "warn", "clamp", "trip"])
def test_torque_bound_saturates_whatever_the_policy(policy: str) -> None:
    w = dogs(torque_bound={"policy": policy})
    v = run(w, tau=[100.0, -25.0])
    assert v.tau_nm.tolist() == ([0.0, 0.0] if policy == "trip" else [40.0, -10.0])
    assert bool(v.flags & Check.TORQUE_BOUND) == (policy != "off")
    assert (v.trip is not None) == (policy == "trip")
    if v.trip is not None:
        assert v.trip.check == "torque_bound" and v.trip.joint == 0 and v.trip.bound == 40


@pytest.mark.parametrize("policy", ["off", "warn", "clamp", "trip"])
def test_torque_slew(policy: str) -> None:
    w = dogs(torque_slew={"policy": policy, "torque_slew_nm_per_s": 1000})  # 1 Nm per cycle
    v = run(w, tau=[5.0, 0.5])
    expected = {"off": [5.0, 0.5], "warn": [5.0, 0.5], "clamp": [1.0, 0.5], "trip": [0.0, 0.0]}[policy]
    assert v.tau_nm.tolist() == pytest.approx(expected)
    assert bool(v.flags & Check.TORQUE_SLEW) == (policy != "off")
    if policy == "clamp":  # the next cycle ramps on from the clamped value
        assert run(w, tau=[5.0, 0.5]).tau_nm.tolist() == pytest.approx([2.0, 0.5])


@pytest.mark.parametrize("policy", ["off", "warn", "clamp", "trip"])
def test_joint_limit(policy: str) -> None:
    w = dogs(joint_limit={"policy": policy, "margin_rad": 0.1})
    assert run(w, q=[1.05, 0.0], tau=[3.0, 1.0]).flags == Check(0)  # inside the margin
    v = run(w, q=[1.2, 0.0], tau=[3.0, 1.0])
    expected = {"off": [3.0, 1.0], "warn": [3.0, 1.0], "clamp": [0.0, 1.0], "trip": [0.0, 0.0]}[policy]
    assert v.tau_nm.tolist() == expected
    assert bool(v.flags & Check.JOINT_LIMIT) == (policy != "off")
    if policy == "clamp":  # torque back toward the range is kept
        assert run(w, q=[1.2, 0.0], tau=[-3.0, 1.0]).tau_nm.tolist() == [-3.0, 1.0]


@pytest.mark.parametrize("policy", ["off", "warn", "clamp", "trip"])
def test_velocity_limit(policy: str) -> None:
    w = dogs(velocity_limit={"policy": policy})
    v = run(w, qdot=[0.0, -4.0], tau=[1.0, -2.0])
    expected = {"off": [1.0, -2.0], "warn": [1.0, -2.0], "clamp": [1.0, 0.0], "trip": [0.0, 0.0]}[policy]
    assert v.tau_nm.tolist() == expected
    assert bool(v.flags & Check.VELOCITY_LIMIT) == (policy != "off")
    if policy == "clamp":  # braking torque is kept
        assert run(w, qdot=[0.0, -4.0], tau=[1.0, 2.0]).tau_nm.tolist() == [1.0, 2.0]


@pytest.mark.parametrize("policy", ["off", "warn", "trip"])
def test_tracking_error(policy: str) -> None:
    w = dogs(tracking_error={"policy": policy, "tracking_error_rad": 0.5})
    assert run(w, e=[0.4, -0.4]).flags == Check(0)
    v = run(w, e=[0.1, -0.6], tau=[1.0, 1.0])
    assert bool(v.flags & Check.TRACKING_ERROR) == (policy != "off")
    assert v.tau_nm.tolist() == ([0.0, 0.0] if policy == "trip" else [1.0, 1.0])
    if v.trip is not None:
        assert v.trip.joint == 1 and v.trip.value == -0.6


def test_clamp_is_refused_where_it_means_nothing() -> None:
    with pytest.raises(ValueError, match="tracking_error"):
        WatchdogsConfig.model_validate({"tracking_error": {"policy": "clamp"}})


@pytest.mark.parametrize("policy", ["off", "warn", "trip"])
def test_link_loss_from_driver_events(policy: str) -> None:
    w = dogs(link_loss={"policy": policy})
    v = run(w, tau=[1.0, 1.0], events=(CommLoss(node=2, missed_cycles=3, t_ns=0),))
    assert bool(v.flags & Check.LINK_LOSS) == (policy != "off")
    if policy == "warn":  # stays flagged while lost (judged on the driver's samples), clears on CommRestored
        assert run(w).flags & Check.LINK_LOSS
        assert not w.check(Z, Z, Z, Z, overruns_in_a_row=1).flags & Check.LINK_LOSS  # no sample: not judged
        assert run(w).flags & Check.LINK_LOSS
        assert not run(w, events=(CommRestored(node=2, t_ns=1),)).flags & Check.LINK_LOSS
    if policy == "trip":
        assert v.trip is not None and v.trip.joint == 1 and "node 2" in v.trip.message


def test_sequence_gap_fires_link_loss() -> None:
    w = dogs(link_loss={"policy": "trip"})
    v = run(w, events=(SeqGap(node=1, lag=3, t_ns=0),))
    assert v.trip is not None and v.trip.check == "link_loss" and "lags by 3" in v.trip.detail


@pytest.mark.parametrize("policy", ["off", "warn", "trip"])
def test_overrun_k_in_a_row(policy: str) -> None:
    w = dogs(overrun={"policy": policy, "overrun_k_in_a_row": 3})
    assert not run(w, overruns=2).flags & Check.OVERRUN
    v = run(w, overruns=3)
    assert bool(v.flags & Check.OVERRUN) == (policy != "off")
    assert (v.trip is not None) == (policy == "trip")


@pytest.mark.parametrize("policy", ["off", "warn", "trip"])
def test_drive_fault_from_emcy_and_states(policy: str) -> None:
    w = dogs(drive_fault={"policy": policy})
    fault = DriveFault(node=1, code=0x2310, name="overcurrent", state=DriveState.FAULT, fault_bits=1, t_ns=0)
    v = run(w, tau=[1.0, 1.0], events=(fault,))
    assert bool(v.flags & Check.DRIVE_FAULT) == (policy != "off")
    if policy == "warn":
        assert run(w, events=(FaultCleared(node=1, t_ns=1),)).flags == Check(0)
        v = run(w, states=(DriveState.ENABLED, DriveState.SAFE_HOLD))
        assert v.flags & Check.DRIVE_FAULT


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["q", "qdot", "e", "tau"])
def test_non_finite_always_trips_with_zero_torque(bad: float, where: str) -> None:
    w = dogs()  # everything else off: non_finite cannot be
    args: dict[str, Any] = {"q": [0.0, 0.0], "qdot": [0.0, 0.0], "e": [0.0, 0.0], "tau": [1.0, 1.0]}
    args[where] = [0.0, bad]
    v = run(w, **args)
    assert v.tau_nm.tolist() == [0.0, 0.0]
    assert v.flags == Check.NON_FINITE and v.trip is not None and v.trip.joint == 1


def test_non_finite_policy_cannot_be_relaxed() -> None:
    with pytest.raises(ValueError, match="non_finite"):
        WatchdogsConfig.model_validate({"non_finite": {"policy": "warn"}})


def test_trip_latches_first_cause_until_reset() -> None:
    w = dogs(torque_bound={"policy": "trip"}, tracking_error={"policy": "trip", "tracking_error_rad": 0.5})
    first = run(w, tau=[50.0, 0.0]).trip
    assert first is not None and first.check == "torque_bound" and first.cycle == 0
    later = run(w, e=[1.0, 0.0], tau=[1.0, 1.0])
    assert later.trip == first and later.tau_nm.tolist() == [0.0, 0.0]
    assert later.flags & Check.TRACKING_ERROR  # later causes are still flagged
    assert w.first_time("torque_bound") and w.counts["tracking_error"] == 1
    assert later.messages["tracking_error"].startswith("joint 0: tracking error")
    assert later.tripped and later.cause == first.message
    w.reset()
    assert not w.tripped and run(w, tau=[1.0, 1.0]).tau_nm.tolist() == [1.0, 1.0]
    assert first.to_dict()["check"] == "torque_bound"


def test_wrong_length_input_trips() -> None:
    w = dogs()
    v = w.check(np.zeros(3), Z, Z, Z)
    assert v.cause.startswith("non_finite")
    assert v.trip is not None and v.trip.check == "non_finite" and "3 values" in v.trip.detail


finite_or_not = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]),
)
vec = st.lists(finite_or_not, min_size=2, max_size=2)
any_policy = st.sampled_from(["off", "warn", "clamp", "trip"])
flag_policy = st.sampled_from(["off", "warn", "trip"])


@settings(max_examples=300, deadline=None)
@given(
    q=vec,
    qdot=vec,
    e=vec,
    taus=st.lists(vec, min_size=1, max_size=5),
    bound=any_policy,
    slew=any_policy,
    joint=any_policy,
    vel=any_policy,
    track=flag_policy,
    overrun=st.booleans(),
)
def test_output_is_finite_and_within_limits_whatever_comes_in(
    q: list[float],
    qdot: list[float],
    e: list[float],
    taus: list[list[float]],
    bound: str,
    slew: str,
    joint: str,
    vel: str,
    track: str,
    overrun: bool,
) -> None:
    w = dogs(
        torque_bound={"policy": bound},
        torque_slew={"policy": slew},
        joint_limit={"policy": joint},
        velocity_limit={"policy": vel},
        tracking_error={"policy": track},
    )
    limit = np.array([40.0, 10.0])
    for tau in taus:
        v = run(w, q=q, qdot=qdot, e=e, tau=tau, overruns=10 if overrun else 0)
        assert np.isfinite(v.tau_nm).all()
        assert (np.abs(v.tau_nm) <= limit).all()
        if w.tripped:
            assert (v.tau_nm == 0).all()


def test_quiet_cycles_report_no_messages_and_policy_is_readable() -> None:
    w = Watchdogs(WatchdogsConfig(), JOINTS, PERIOD)
    v = run(w, tau=[1.0, 1.0])
    assert not v.messages and not v.tripped and v.cause == ""
    assert w.policy("torque_bound") == "clamp" and w.policy("non_finite") == "trip"


def test_a_trip_names_the_joint_of_the_node_its_message_names() -> None:
    w = dogs(link_loss={"policy": "trip"})
    v = run(w, events=(CommLoss(1, 3, 0), CommLoss(2, 3, 0)))
    assert v.trip is not None and v.trip.detail.startswith("node 2") and v.trip.joint == 1
    w = dogs(drive_fault={"policy": "trip"})
    v = run(
        w,
        events=(DriveFault(2, 0x2310, "overcurrent", DriveState.FAULT, 2, 0),),
        states=(DriveState.ENABLED, DriveState.FAULT),
    )
    assert v.trip is not None and "node 2" in v.trip.detail and v.trip.joint == 1


def test_huge_finite_inputs_pass_as_before_and_an_overflowing_sum_trips() -> None:
    # the quiet test runs on bounds clipped to +-max/(k+1): a value beyond them takes the full path,
    # which lets a finite cycle through (no check bounds q here) and trips one whose sum overflows
    w = dogs()
    big = np.array([1e308, -1e308])  # beyond the clipped bounds, and its sum is 0
    v = w.check(big, Z, Z, Z)
    assert not v.tripped and v.flags == 0 and v.tau_nm.tolist() == [0.0, 0.0]
    v = w.check(np.array([1.7e308, 1.7e308]), Z, Z, Z)
    assert v.tripped and v.trip is not None and v.trip.detail == "values overflow"
