"""Each injected fault has its observable effect, deterministically, in lock-step."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from hilctl.control.model import TwoLinkModel
from hilctl_drivers.base import DriveState, JointSample
from hilctl_drivers.codec import RejectReason
from hilctl_drivers.supervision import (
    CommLoss,
    CommRestored,
    DriveFault,
    FaultCleared,
    Foreign,
    ReorderedFeedback,
    SeqGap,
)
from hilctl_sim.faults import FaultConfig
from hilctl_sim.truth import TruthRecorder, load_truth
from hilctl_sim.virtual_arm import VirtualArmConfig

RigFactory = Callable[..., Any]
MODEL = TwoLinkModel()


def _hold(s: JointSample) -> np.ndarray:
    """Gravity compensation plus a soft PD around 0.3 rad: the arm moves but stays in range."""
    return MODEL.G(s.q_rad) + 20.0 * (0.3 - s.q_rad) - 2.0 * s.qdot_rad_s


def _run(rig: Any, cycles: int, *, write: bool = True) -> tuple[list[JointSample], list[Any]]:
    drv = rig.driver
    if drv.state.value == "closed":
        drv.open()
        drv.enable()
    rig.truth_at_sync.clear()
    samples = []
    for _ in range(cycles):
        s = rig.read()
        samples.append(s)
        if write:
            drv.write(_hold(s))
    return samples, list(rig.truth_at_sync)


def _events(samples: list[JointSample], kind: type) -> list[Any]:
    return [e for s in samples for e in s.events if isinstance(e, kind)]


def test_dropped_commands_trip_only_that_drives_watchdog(lockstep: RigFactory) -> None:
    rig = lockstep(
        faults={"frames": [{"action": "drop", "frame": "command", "node": 1, "start_s": 0.1, "duration_s": 0.05}]}
    )
    samples, _ = _run(rig, 300)
    assert [(e.node, e.name) for e in _events(samples, DriveFault)] == [(1, "watchdog")]
    assert rig.arm.states[0] in (DriveState.SAFE_HOLD, DriveState.TORQUE_OFF)
    assert rig.arm.states[1] is DriveState.ENABLED
    assert rig.arm.faults.counts["drop"] >= 20


def test_dropped_feedback_is_not_fresh(lockstep: RigFactory) -> None:
    rig = lockstep(
        faults={"frames": [{"action": "drop", "direction": "tx", "frame": "feedback", "node": 1, "rate": 0.3}]}
    )
    samples, _ = _run(rig, 1000)
    stale = np.array([not s.fresh[0] for s in samples])
    assert 0.2 < stale.mean() < 0.4
    assert all(s.fresh[1] for s in samples)


def test_delayed_feedback_arrives_late_and_is_not_used(lockstep: RigFactory) -> None:
    rig = lockstep(
        faults={
            "frames": [
                {
                    "action": "delay",
                    "direction": "tx",
                    "frame": "feedback",
                    "node": 2,
                    "delay_s": 0.0025,
                    "start_s": 0.1,
                    "duration_s": 0.02,
                }
            ]
        }
    )
    samples, _ = _run(rig, 200)
    # the first three SYNCs of the window get nothing (a silent drive: comm loss); then each SYNC
    # gets the frame of 3 SYNCs ago, which only its seq echo betrays: not fresh (its values are 3
    # cycles old), late, and not a sequence gap (the echo advances)
    stale = [i for i, s in enumerate(samples) if not s.fresh[1]]
    assert 20 <= len(stale) <= 23 and stale == list(range(stale[0], stale[0] + len(stale)))
    assert _events(samples, SeqGap) == []
    assert [(e.node, e.late, e.missed_cycles) for e in _events(samples, CommLoss)] == [(2, False, 3)]
    assert rig.driver.late_feedback >= 17
    assert all(s.fresh[0] for s in samples)


def test_lost_commands_show_as_a_stuck_seq_echo(lockstep: RigFactory) -> None:
    rig = lockstep(
        faults={
            "frames": [
                {
                    "action": "drop",
                    "direction": "rx",
                    "frame": "command",
                    "node": 1,
                    "start_s": 0.1,
                    "duration_s": 0.008,
                }
            ]
        }
    )
    samples, _ = _run(rig, 200)
    # the drive answers every SYNC on time, echoing the last command it got: lag 1, 2, 3 > 2 -> a gap
    assert [(e.node, e.lag) for e in _events(samples, SeqGap)] == [(1, 3)]
    assert sum(not s.fresh[0] for s in samples) == 8
    assert _events(samples, CommLoss) == []  # answered every time, and old by 8 < 10 commands


def test_a_stuck_echo_never_passes_for_fresh_and_an_ambiguous_move_stays_uncertain(lockstep: RigFactory) -> None:
    # 40 commands lost: the stuck echo equals the last command's low 5 bits again at 32
    rig = lockstep(
        faults={
            "frames": [
                {"action": "drop", "direction": "rx", "frame": "command", "node": 1, "start_s": 0.1, "duration_s": 0.04}
            ]
        }
    )
    samples, _ = _run(rig, 300)
    stale = [i for i, s in enumerate(samples) if not s.fresh[0]]
    # the drive's watchdog tripped after 20 ms (safe-hold: latched, so it applies no command torque);
    # when its echo moves again, its bits cannot tell 8 commands from 40: the count is uncertain and
    # nothing the drive reports can prove it, so its data is never taken for fresh again
    assert stale == list(range(stale[0], 300)) and stale[0] == 100
    assert rig.arm.drives[0].state in (DriveState.SAFE_HOLD, DriveState.TORQUE_OFF)
    assert [(e.node, e.late, e.missed_cycles) for e in _events(samples, CommLoss)] == [(1, True, 10)]
    assert _events(samples, CommRestored) == []
    assert [(e.node, e.lag) for e in _events(samples, SeqGap)] == [(1, 3)]
    assert all(s.fresh[1] for s in samples)


def test_corrupted_commands_are_rejected_by_crc(lockstep: RigFactory) -> None:
    rig = lockstep(
        faults={"frames": [{"action": "corrupt", "frame": "command", "node": 1, "start_s": 0.1, "duration_s": 0.1}]}
    )
    samples, _ = _run(rig, 300)
    assert rig.arm.decoder.rejected[RejectReason.BAD_CRC] == rig.arm.faults.counts["corrupt"] >= 90
    assert [(e.node, e.name) for e in _events(samples, DriveFault)] == [(1, "watchdog")]


def test_stuck_encoder_reports_a_frozen_position(lockstep: RigFactory) -> None:
    rig = lockstep(q0_rad=(0.0, 0.0), faults={"stuck_encoder": [{"node": 1, "start_s": 0.1}]})
    samples, truth = _run(rig, 400)
    reported = np.array([s.q_rad[0] for s in samples[150:]])
    real = np.array([t.q_rad[0] for t in truth[150:]])
    assert np.ptp(reported) == 0.0
    assert np.ptp(real) > 0.01


def test_drive_fault_emcy_reaches_host_then_recovers(lockstep: RigFactory) -> None:
    rig = lockstep(faults={"drive_faults": [{"node": 2, "at_s": 0.2, "code": "overcurrent"}]})
    samples, truth = _run(rig, 300)
    faults = _events(samples, DriveFault)
    assert [(e.node, e.name, e.state) for e in faults] == [(2, "overcurrent", DriveState.FAULT)]
    assert samples[-1].states == (DriveState.ENABLED, DriveState.FAULT)
    assert truth[-1].tau_applied_nm[1] == 0.0
    rig.driver.disable()
    rig.driver.enable()
    assert rig.arm.states == (DriveState.ENABLED, DriveState.ENABLED)


def test_sensor_outliers_spike_at_their_rate(lockstep: RigFactory) -> None:
    rig = lockstep(faults={"outliers": [{"node": 1, "rate": 0.05, "magnitude_rad": 0.1}]})
    samples, truth = _run(rig, 1000)
    err = np.abs(np.array([s.q_rad[0] - t.q_rad[0] for s, t in zip(samples, truth)]))
    spikes = err > 0.05
    assert np.all(np.abs(err[spikes] - 0.1) < 1e-5)
    assert 20 < spikes.sum() < 90 and spikes.sum() == rig.arm.faults.counts["outlier"]


def test_encoder_noise_has_its_deviation(lockstep: RigFactory) -> None:
    rig = lockstep(drive={"encoder_noise_rad": 1e-3})
    samples, truth = _run(rig, 1000)
    err = np.array([s.q_rad - t.q_rad for s, t in zip(samples, truth)])
    assert err.std(axis=0) == pytest.approx([1e-3, 1e-3], rel=0.15)


def test_paper_disturbance_added_after_saturation(lockstep: RigFactory) -> None:
    rig = lockstep(drive={"torque_limit_nm": 40.0}, disturbance={"mean_nm": 5.0, "variance_nm2": 5.0, "start_s": 0.5})
    samples, truth = _run(rig, 1500)
    w = np.array([t.tau_disturbance_nm for t in truth])
    t_s = np.array([t.t_s for t in truth])
    assert np.all(w[t_s <= 0.5] == 0.0)
    after = w[t_s > 0.51]
    assert after.mean() == pytest.approx(5.0, abs=0.3)
    assert after.var() == pytest.approx(5.0, rel=0.2)
    # the drive's feedback torque is its own output, never more than its limit
    assert max(np.abs(s.tau_nm).max() for s in samples) <= 40.0


def test_lockstep_is_deterministic(lockstep: RigFactory) -> None:
    cfg: dict[str, Any] = {
        "seed": 7,
        "drive": {"encoder_noise_rad": 1e-4},
        "faults": {"frames": [{"action": "drop", "direction": "tx", "rate": 0.1}]},
    }
    a, _ = _run(lockstep(**cfg), 300)
    b, _ = _run(lockstep(**cfg), 300)
    assert np.array_equal(np.array([s.q_rad for s in a]), np.array([s.q_rad for s in b]))
    assert [list(s.fresh) for s in a] == [list(s.fresh) for s in b]
    c, _ = _run(lockstep(**{**cfg, "seed": 8}), 300)
    assert not np.array_equal(np.array([s.q_rad for s in a]), np.array([s.q_rad for s in c]))


def test_fault_reset_clears_with_emcy_zero(lockstep: RigFactory) -> None:
    rig = lockstep(faults={"drive_faults": [{"node": 1, "at_s": 0.01}]})
    _run(rig, 50)
    rig.driver.disable()
    rig.driver.enable()
    samples, _ = _run(rig, 2)
    assert rig.arm.states == (DriveState.ENABLED,) * 2
    assert rig.arm.drives[0].fault_bits == 0
    assert [e.node for e in _events(samples, FaultCleared)] == [1]  # seen during enable(), handed on


@pytest.mark.parametrize(
    ("cfg", "field"),
    [
        ({"period_s": 0.0015}, "period_s"),
        ({"q0_rad": (0.0,)}, "q0_rad"),
        ({"node_ids": (1, 1)}, "node_ids"),
        ({"drive": {"torque_limit_nm": -1}}, "torque_limit_nm"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_bad_arm_config_names_the_field(cfg: dict[str, Any], field: str) -> None:
    with pytest.raises(ValidationError, match=field):
        VirtualArmConfig(**cfg)


def test_bad_fault_config_names_the_field() -> None:
    with pytest.raises(ValidationError, match="delay_s"):
        FaultConfig(frames=[{"action": "delay"}])  # type: ignore[list-item]
    with pytest.raises(ValidationError, match="node"):
        FaultConfig(silent=[{"node": 9}])  # type: ignore[list-item]


def test_ground_truth_recorded_per_physics_step(lockstep: RigFactory, tmp_path: Path) -> None:
    path = tmp_path / "truth.npz"
    rig = lockstep(period_s=0.002, record_path=str(path))
    _run(rig, 60)
    rig.arm.close()
    z = load_truth(path)
    assert len(z["t_s"]) == 2 * 60  # enabling moves no simulated time
    assert np.allclose(np.diff(z["t_s"]), 1e-3)
    assert z["q_rad"].shape == (120, 2) and z["states"][-1].tolist() == [1, 1]
    rec = TruthRecorder(2)
    rec.CHUNK_ROWS = 7  # rows across several chunks come back in order
    for _ in range(20):
        rec.append(rig.arm.truth(), 0)
    assert len(rec) == 20 and rec.arrays()["q_rad"].shape == (20, 2)


def test_corrupted_feedback_is_rejected_by_crc_counted_and_never_used(lockstep: RigFactory) -> None:
    """One flipped bit in a FEEDBACK (the injector's corruption) fails its CRC: protocol 2 took
    184 Nm and positions 8.4 rad off as measurements."""
    rig = lockstep(faults={"frames": [{"action": "corrupt", "direction": "tx", "frame": "feedback", "rate": 0.2}]})
    samples, truths = _run(rig, 500)
    corrupt = rig.arm.faults.counts["corrupt"]
    assert rig.driver.decoder.rejected == {RejectReason.BAD_CRC: corrupt} and 120 < corrupt < 280
    assert rig.driver.counters()["rejected_frames"] == {RejectReason.BAD_CRC: corrupt}
    for s, truth in zip(samples, truths):
        fresh = s.fresh
        # every value the host holds came from an intact frame: fresh ones are this SYNC's truth
        assert np.abs(s.q_rad[fresh] - truth.q_rad[fresh]).max(initial=0.0) <= 0.5e-6 + 1e-12
    assert 0.1 < np.mean([not s.fresh.all() for s in samples]) < 0.5


def test_reordered_and_late_feedback_is_classified_never_a_foreign_commander(lockstep: RigFactory) -> None:
    """A third of node 1's answers held back 1.5 periods: they arrive after newer ones (reordered)
    or after their SYNC (late); a burst window delays every answer. None is a foreign commander."""
    delay = {"action": "delay", "direction": "tx", "frame": "feedback", "node": 1}
    rig = lockstep(
        faults={
            "frames": [
                {**delay, "delay_s": 0.0015, "rate": 0.33, "start_s": 0.05, "duration_s": 0.2},
                {**delay, "delay_s": 0.004, "start_s": 0.3, "duration_s": 0.05},
            ]
        }
    )
    samples, _ = _run(rig, 500)
    events = [e for s in samples for e in s.events]
    assert not [e for e in events if isinstance(e, Foreign)]
    assert rig.driver.reordered_feedback > 10 and _events(samples, ReorderedFeedback)
    assert rig.driver.late_feedback > 10
    assert all(s.fresh.all() for s in samples[400:])  # and the link is fresh again after the bursts


def test_feedback_64_cycles_late_is_never_re_anchored_as_fresh(lockstep: RigFactory) -> None:
    """A link that delays node 1's answers by 64 periods (twice the 5-bit echo's period): each one's
    bits name the newest command. Protocol 2 re-anchored it as fresh after two on-time matches; the
    applied torque it carries is the one sent 64 commands earlier, so it stays 64 old. Once the
    delay ends, the torque proves the current answers current again."""
    rig = lockstep(
        faults={
            "frames": [
                {
                    "action": "delay",
                    "direction": "tx",
                    "frame": "feedback",
                    "node": 1,
                    "delay_s": 0.064,
                    "start_s": 0.1,
                    "duration_s": 0.4,
                }
            ]
        },
        driver_options={"stale_limit": 31},
    )
    samples, _ = _run(rig, 800)
    fresh = np.array([s.fresh[0] for s in samples])
    assert not fresh[100:500].any()  # 64 late all along the window: never fresh
    assert fresh[600:].all()  # and proved current again after it
    assert [(e.node, e.late) for e in _events(samples, CommLoss)] == [(1, False)]
    assert not [e for s in samples for e in s.events if isinstance(e, Foreign)]
