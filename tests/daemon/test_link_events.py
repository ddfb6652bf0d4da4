"""Every link event and every watchdog episode reaches the log, and ``analyze --json`` counts them."""

from __future__ import annotations

from pathlib import Path

from hilctl.config.loader import load_profile
from hilctl.recorder.reader import read_log
from tests.daemon.conftest import hilctl, summary_of

#: two feedback bursts of a joint, each longer than the comm-loss threshold: two losses, two restores
BURST_S = (load_profile("sim-nominal").profile.driver.feedback_timeout_cycles + 5) * 1e-3
BURSTS = (
    'sim.faults.frames=[{"action": "drop", "direction": "tx", "frame": "feedback", "node": 1, '
    f'"start_s": 0.5, "duration_s": {BURST_S}}}, {{"action": "drop", "direction": "tx", "frame": "feedback", '
    f'"node": 1, "start_s": 1.0, "duration_s": {BURST_S}}}]'
)


def test_a_second_comm_loss_and_each_restore_are_logged(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl(
        "run",
        "sim-nominal",
        "--lockstep",
        "--duration",
        "1.5",
        "--out",
        str(tmp_path),
        "--json",
        "--set",
        BURSTS,
        "--set",
        "watchdogs.link_loss.policy=warn",
        env=hil_env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = summary_of(proc)
    assert summary["link_events"]["comm_loss"] == 2 and summary["link_events"]["comm_restored"] == 2
    log = read_log(summary["log"])
    losses = [e for e in log.events if e["kind"] == "link" and e["type"] == "comm_loss"]
    limit_s = load_profile("sim-nominal").profile.driver.feedback_timeout_cycles * 1e-3
    assert [e["node"] for e in losses] == [1, 1]
    # each detected after the profile's count of silent SYNCs into its burst, to the cycle
    assert [abs(e["t_s"] - start - limit_s) <= 1.5e-3 for e, start in zip(losses, (0.5, 1.0))] == [True, True]
    # the link_loss check fired in two episodes, each logged when it started and when it cleared
    episodes = [
        (e["state"], e["cycles"] > 0) for e in log.events if e["kind"] == "watchdog" and e["check"] == "link_loss"
    ]
    assert episodes == [("fired", True), ("cleared", True)] * 2
    assert summary["watchdog"]["link_loss"] > 0
    # the driver's counters saw the lost answers
    assert summary["driver"]["not_fresh_feedback"] >= 2 * BURST_S * 1000


def test_run_refuses_a_rate_the_virtual_arm_cannot_step(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl(
        "run", "sim-nominal", "--lockstep", "--set", "deployment.rate_hz=2000", "--out", str(tmp_path), env=hil_env
    )
    assert proc.returncode == 1
    assert "deployment.rate_hz" in proc.stderr and "Traceback" not in proc.stderr
    assert not any(tmp_path.iterdir())  # refused before anything ran


def test_a_clean_end_ramps_down_and_disables_before_any_watchdog(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl(
        "run", "sim-nominal", "--lockstep", "--duration", "0.5", "--out", str(tmp_path), "--json", env=hil_env
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    log = read_log(summary_of(proc)["log"])
    states = [e for e in log.events if e["kind"] == "state"]
    assert [e["state"] for e in states] == ["enabled", "completed", "disabled"]
    assert states[-1]["drive_states"] == ["disabled", "disabled"]
    # no drive fell back on its watchdog (EMCY 0x8130) at the end
    assert not [e for e in log.events if e["kind"] == "link" and e["type"] == "drive_fault"]
