"""The virtual arm in its own process on its own clock, on the unix and the Zenoh bus; the driver in the test."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest
from scipy.spatial import cKDTree

from hilctl.config.profile import RealtimeConfig
from hilctl.control.model import TwoLinkModel
from hilctl_drivers.base import DriveState
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.realtime import realtime_section
from hilctl_drivers.supervision import CommLoss, SeqGap
from hilctl_drivers.unix_bus import UnixCanBus
from hilctl_drivers.zenoh_bus import ZenohBus, free_loopback_endpoint
from hilctl_sim.arm_process import main
from hilctl_sim.truth import load_truth
from hilctl_sim.virtual_arm import VirtualArmConfig

CYCLES = 3000
Q_HOLD = np.array([0.4, -0.2])


@dataclass
class ArmProcess:
    proc: subprocess.Popen[str]
    cfg: VirtualArmConfig
    truth: Path
    open_bus: Callable[[], can.BusABC]


def _start_arm(tmp_path: Path, cfg: VirtualArmConfig, bus: str) -> ArmProcess:
    """The arm process on ``bus`` (``unix``: its directory under ``tmp_path``, FIFO as a deployment runs
    it; ``zenoh``: a fresh port)."""
    cfg_file = tmp_path / "arm.json"
    cfg_file.write_text(cfg.model_dump_json())
    truth = tmp_path / "truth.npz"
    argv = [sys.executable, "-m", "hilctl_sim.arm_process", "--config", str(cfg_file), "--record", str(truth)]
    if bus == "unix":
        channel = tmp_path / "can"
        argv += ["--unix-channel", str(channel), "--host-pid", str(os.getpid()), "--sched-fifo", "81"]

        def open_bus() -> can.BusABC:
            return UnixCanBus(str(channel))
    else:
        endpoint = free_loopback_endpoint()
        argv += ["--zenoh-listen", endpoint, "--no-auth"]

        def open_bus() -> can.BusABC:
            return ZenohBus("hil0", connect=[endpoint])

    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return ArmProcess(proc, cfg, truth, open_bus)


@pytest.fixture(params=["unix", "zenoh"])
def arm_process(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[ArmProcess]:
    # a 0.2 s drive watchdog: the shared CI cores may stall the host a few ms, that is not the test
    arm = _start_arm(tmp_path, VirtualArmConfig(q0_rad=tuple(Q_HOLD), drive={"watchdog_timeout_s": 0.2}), request.param)
    try:
        yield arm
    finally:
        if arm.proc.poll() is None:
            arm.proc.kill()
            arm.proc.wait()


def _linked(bus: can.BusABC, proc: subprocess.Popen[str]) -> None:
    """Wait (bounded) for the arm's first HEARTBEAT: the link is up."""
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and proc.poll() is None:
        msg = bus.recv(0.1)
        if msg is not None and 0x701 <= msg.arbitration_id <= 0x707:
            return
    proc.kill()
    _, err = proc.communicate(timeout=20)
    raise AssertionError(f"no heartbeat from the arm process (exit {proc.returncode}): {err}")


def test_cross_process_1khz_every_cycle_gets_its_feedback(arm_process: ArmProcess) -> None:
    proc, cfg, truth_path = arm_process.proc, arm_process.cfg, arm_process.truth
    bus = arm_process.open_bus()
    _linked(bus, proc)
    # an answer may wait a stalled machine out (0.5 s): every cycle's feedback is the behaviour here
    drv = CanArmDriver(bus, cfg.joint_infos(), feedback_timeout_s=0.5, own_bus=True)
    model = TwoLinkModel()
    rtt_us = np.empty(CYCLES)
    q_fb = np.empty((CYCLES, 2))
    events: list[object] = []
    fresh = 0
    with drv:
        drv.enable()
        deadline = time.monotonic()
        for k in range(CYCLES):
            deadline += 1e-3
            if (pause := deadline - time.monotonic()) > 0:
                time.sleep(pause)
            t0 = time.perf_counter()
            s = drv.read()
            rtt_us[k] = (time.perf_counter() - t0) * 1e6
            fresh += int(s.fresh.all())
            q_fb[k] = s.q_rad
            events += s.events
            assert s.states == (DriveState.ENABLED,) * 2
            drv.write(model.G(s.q_rad) + 30.0 * (Q_HOLD - s.q_rad) - 3.0 * s.qdot_rad_s)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0
    assert proc.stderr is not None and "stopped" in proc.stderr.read()
    print(
        f"\n{bus.channel_info}: SYNC->feedback round trip over {CYCLES} cycles: "
        f"median {np.median(rtt_us):.0f} us, p99 {np.percentile(rtt_us, 99):.0f} us, max {rtt_us.max():.0f} us"
    )
    assert fresh == CYCLES
    assert not [e for e in events if isinstance(e, (CommLoss, SeqGap))]
    # every reported position is one the arm really had (ground truth), within the protocol's 1 urad
    truth = load_truth(truth_path)
    assert len(truth["t_s"]) > 0
    dist, _ = cKDTree(truth["q_rad"]).query(q_fb, p=np.inf)
    assert dist.max() <= 0.5e-6 + 1e-9
    assert np.all(truth["states"][-1] == int(DriveState.DISABLED))  # close() disabled the drives


def test_arm_process_bad_config_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "arm.json"
    bad.write_text('{"period_s": -1}')
    assert main(["--config", str(bad), "--zenoh-listen", free_loopback_endpoint()]) == 2
    assert "period_s" in capsys.readouterr().err


def test_a_stalled_arm_process_pauses_its_simulation_instead_of_tripping_its_drives(tmp_path: Path) -> None:
    # the simulating process is stopped for 45 ms with the host commanding all along: bursting
    # through the stall would show the drives 45 ms of simulated silence (watchdog 30 ms)
    cfg = VirtualArmConfig(q0_rad=tuple(Q_HOLD), drive={"watchdog_timeout_s": 0.03})
    # the arm FIFO above this test's host loop, itself FIFO (as a deployment runs them): the SIGSTOP
    # is then the stall, not the machine's other work
    arm = _start_arm(tmp_path, cfg, "unix")
    proc = arm.proc
    try:
        bus = arm.open_bus()
        _linked(bus, proc)
        drv = CanArmDriver(
            bus, cfg.joint_infos(), feedback_timeout_s=0.0007, own_bus=True, missing_limit=15, stale_limit=15
        )  # link events are not this test
        model = TwoLinkModel()
        states = []
        with drv, realtime_section(RealtimeConfig(sched_fifo=True, priority=80, mlockall=False)) as refused:
            if refused:
                pytest.skip(f"the host loop cannot run FIFO here: {refused}")
            drv.enable()
            deadline = time.monotonic()
            for k in range(1000):
                deadline += 1e-3
                if (pause := deadline - time.monotonic()) > 0:
                    time.sleep(pause)
                if k == 300:
                    proc.send_signal(signal.SIGSTOP)
                    stopped_at = time.monotonic()
                if k > 300 and stopped_at and time.monotonic() - stopped_at >= 0.045:
                    proc.send_signal(signal.SIGCONT)
                    stopped_at = 0.0
                s = drv.read()
                states.append(s.states)
                drv.write(model.G(s.q_rad) + 30.0 * (Q_HOLD - s.q_rad) - 3.0 * s.qdot_rad_s)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
        assert proc.stderr is not None
        err = proc.stderr.read()
        overruns = int(err.split(" SYNCs, ")[1].split(" overruns")[0])
        assert overruns >= 1, err  # the stall was seen and the grid restarted
        assert all(st == (DriveState.ENABLED,) * 2 for st in states[-100:]), states[-100:]
        assert not any(DriveState.SAFE_HOLD in st for st in states)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_the_lag_limit_leaves_the_drive_watchdog_a_host_period() -> None:
    assert VirtualArmConfig(period_s=1e-3).lag_limit_s == pytest.approx(0.0095)
    assert VirtualArmConfig(period_s=1e-2, timestep_s=1e-3).lag_limit_s == pytest.approx(0.005)
    with pytest.raises(ValueError, match="max_lag_s .* plus period_s .* must stay below drive.watchdog_timeout_s"):
        VirtualArmConfig(period_s=1e-2, timestep_s=1e-3, max_lag_s=0.012)
