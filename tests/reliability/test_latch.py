"""The latch only its owner clears, and a commander that follows the echo (issue 19 items 1-2).

Each attack runs against a host that enabled the drives, ran, ESTOPped them and exited, leaving
them latched: a sweep of every seq (0..255, twice) with fault resets, enables and 300 Nm, with
SESSION resets and claims counted up from 0, then a second host that enables as a confused one
would. Over the raw CAN path (the in-process bus: no authentication at all) and over Zenoh to
the arm process on mutual TLS, the attacker holding the host's own credentials (what mTLS cannot
stop). Every drive must stay latched, never enabled, and every attempt is counted and reported.

An echo-following commander (it reads each FEEDBACK and sends the next seq with its own torque,
guessing the seq's upper bits) is caught by the applied-torque check: in lock-step in
``test_foreign_commander.py``, in realtime here over Zenoh, at the first FEEDBACK that shows it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest

from hilctl.exceptions import DriveFaultError
from hilctl_drivers.base import DriveState, JointInfo
from hilctl_drivers.bus import send_all
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.codec import (
    FEEDBACK_BASE,
    HEARTBEAT_BASE,
    Command,
    Decoder,
    Emcy,
    EmcyCode,
    Feedback,
    Heartbeat,
    Session,
    SessionAction,
    Sync,
    message,
)
from hilctl_drivers.supervision import CommandMismatch, Foreign, ForeignCommand
from hilctl_drivers.tls import (
    DRIVES_CN,
    DeploymentCredentials,
    TlsFiles,
    create_deployment_credentials,
    tls_arguments,
)
from hilctl_drivers.zenoh_bus import ZenohBus, free_loopback_endpoint
from hilctl_sim.virtual_arm import VirtualArmConfig
from tests.sim.conftest import Rig, lockstep  # noqa: F401  (the fixture)

NODES = (1, 2)
#: attempts of one sweep per node and seq: fault-reset COMMAND, SESSION reset, SESSION claim
ATTEMPTS_PER_SEQ = 3
FOLLOW_S = 10.0  # the realtime follower's time budget (it needs a handful of cycles)


def _sweep_frames(round_: int, seq: int) -> list[can.Message]:
    """One step of the sweep: every way to reset and enable a drive, with this seq and value."""
    frames = []
    for n in NODES:
        frames += [
            message(Command(n, 0.0, False, True, seq)),
            message(Session(n, round_ * 256 + seq, SessionAction.RESET)),
            message(Session(n, seq, SessionAction.CLAIM)),
            message(Command(n, 300.0, True, False, (seq + 1) & 0xFF)),
        ]
    return [*frames, message(Sync(seq))]


@dataclass
class Heard:
    """What the attacker's bus heard from the drives."""

    states: set[DriveState]
    refusals: int  # EMCY 0xFF01


def _listen(bus: can.BusABC, heard: Heard, seconds: float) -> None:
    """Take what the drives sent: what has arrived (``seconds`` 0), or for ``seconds``."""
    dec = Decoder(NODES)
    deadline = time.monotonic() + seconds
    while True:
        left = deadline - time.monotonic()
        msg = bus.recv(min(max(left, 0.0), 0.05))
        if msg is None:
            if left <= 0:
                return
            continue
        frame = dec.decode(msg.arbitration_id, msg.data)
        if isinstance(frame, Feedback | Heartbeat):
            heard.states.add(frame.state)
        elif isinstance(frame, Emcy) and frame.code == EmcyCode.RESET_REFUSED:
            heard.refusals += 1


def _a_confused_second_host_cannot_enable(bus: can.BusABC, joints: tuple[JointInfo, ...], **kw: object) -> None:
    second = CanArmDriver(bus, joints, enable_timeout_s=0.3, **kw)  # type: ignore[arg-type]
    second.open()
    with pytest.raises(DriveFaultError, match="latched by another session"):
        second.enable()
    second.close()


# ---------------------------------------------------------------- the raw CAN path (in-process bus)


def test_raw_can_sweep_and_second_host_cannot_re_enable_latched_drives(lockstep: Rig) -> None:  # noqa: F811
    rig = lockstep()
    rig.driver.open()
    rig.driver.enable()
    for _ in range(20):
        rig.read()
        rig.driver.write([5.0, -5.0])
    rig.driver.estop(1)
    for _ in range(5):
        rig.read()
    rig.driver.close()  # the daemon exits; the drives' firmware keeps its latch
    assert all(d.estop_latched for d in rig.arm.drives)
    heard = Heard(set(), 0)
    worst_nm, true_states = 0.0, set()
    for round_ in range(2):
        for seq in range(256):
            send_all(rig.host_bus, _sweep_frames(round_, seq))
            _listen(rig.host_bus, heard, 0)
            rig.arm.advance()  # a period of drive time per step: the lockout runs on it
            truth = rig.arm.truth()
            worst_nm = max(worst_nm, float(np.abs(truth.tau_applied_nm).max()))
            true_states |= set(truth.states)
    _a_confused_second_host_cannot_enable(rig.host_bus, rig.arm.config.joint_infos(), clock_ns=rig.link.clock_ns)
    _listen(rig.host_bus, heard, 0)
    assert DriveState.ENABLED not in heard.states
    for d in rig.arm.drives:
        assert d.estop_latched and d.state is DriveState.TORQUE_OFF
        assert d.refused_resets >= 2 * 256 * ATTEMPTS_PER_SEQ  # every attempt counted
    assert DriveState.ENABLED not in true_states
    # safe-hold damping, then torque-off: not one of the 300 Nm commands applied
    assert worst_nm <= rig.arm.config.drive.safe_hold_torque_cap_nm
    # reported: one EMCY per drive for each lockout window (0.1 s of the sweep's 0.512 s), not a flood
    assert 2 * 5 <= heard.refusals <= 2 * 8


# ---------------------------------------------------------------- over Zenoh, to the arm process on mTLS


@dataclass
class ArmProcess:
    endpoint: str
    creds: DeploymentCredentials
    proc: subprocess.Popen[str]
    config: VirtualArmConfig

    def stop(self) -> str:
        """SIGTERM, then the arm's stderr (its closing line counts the refused attempts)."""
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=20)
        assert self.proc.returncode == 0, err[-2000:]
        return err


@pytest.fixture
def arm_process(tmp_path: Path) -> Iterator[ArmProcess]:
    creds = create_deployment_credentials(tmp_path / "tls")
    endpoint = free_loopback_endpoint("tls")
    # a 0.2 s drive watchdog: the shared CI cores may stall the host a few ms, that is not the test
    cfg = VirtualArmConfig(drive={"watchdog_timeout_s": 0.2})
    (tmp_path / "arm.json").write_text(cfg.model_dump_json())
    argv = [sys.executable, "-m", "hilctl_sim.arm_process", "--config", str(tmp_path / "arm.json")]
    proc = subprocess.Popen(
        [*argv, "--zenoh-listen", endpoint, *tls_arguments(creds.drives)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        yield ArmProcess(endpoint, creds, proc, cfg)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=20)


def _host_bus(arm: ArmProcess) -> ZenohBus:
    bus = ZenohBus("hil0", connect=[arm.endpoint], tls=arm.creds.host)
    heard = Heard(set(), 0)
    _listen_until_heartbeat(bus, heard)
    return bus


def _listen_until_heartbeat(bus: ZenohBus, heard: Heard) -> None:
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is not None and HEARTBEAT_BASE < msg.arbitration_id <= HEARTBEAT_BASE + 7:
            return
    raise AssertionError("no heartbeat from the arm process")


def _run_and_estop(arm: ArmProcess, cycles: int = 200) -> None:
    """The owner: enable, run at about 1 kHz, ESTOP, listen, exit."""
    drv = CanArmDriver(_host_bus(arm), arm.config.joint_infos(), feedback_timeout_s=0.05, own_bus=True)
    drv.open()
    drv.enable()
    deadline = time.monotonic()
    for _ in range(cycles):
        deadline += 1e-3
        if (pause := deadline - time.monotonic()) > 0:
            time.sleep(pause)
        drv.read()
        drv.write([2.0, -2.0])
    drv.estop(1)
    for _ in range(20):
        drv.read()
    drv.close()


def test_zenoh_sweep_with_the_host_credentials_and_second_host_cannot_re_enable(arm_process: ArmProcess) -> None:
    _run_and_estop(arm_process)
    attacker = _host_bus(arm_process)  # a second session with the host's own certificate
    heard = Heard(set(), 0)
    try:
        for round_ in range(2):
            for seq in range(256):
                send_all(attacker, _sweep_frames(round_, seq))
                _listen(attacker, heard, 0)
                time.sleep(0.001)
        _a_confused_second_host_cannot_enable(attacker, arm_process.config.joint_infos(), feedback_timeout_s=0.05)
        _listen(attacker, heard, 0.5)  # the drives' heartbeats and answers after the attack
    finally:
        attacker.shutdown()
    assert heard.states and DriveState.ENABLED not in heard.states
    assert heard.refusals >= 2  # refused attempts reported on the bus (EMCY 0xFF01) ...
    err = arm_process.stop()
    line = next(ln for ln in err.splitlines() if "refused resets" in ln)
    refused = [int(x) for x in line.split("refused resets ")[1].split(",")]
    assert all(r >= 2 * 256 * ATTEMPTS_PER_SEQ for r in refused), line  # ... and counted, every one


def test_an_echo_following_commander_is_detected_in_realtime(arm_process: ArmProcess) -> None:
    """It reads each FEEDBACK, sends the echo's next seq (guessing the upper bits) with -40 Nm,
    racing the host's own command. The first FEEDBACK that shows its torque is a foreign commander."""
    follower = _follow(arm_process.endpoint, arm_process.creds.host)
    assert follower.stdout is not None and follower.stdout.readline().strip() == "ready"  # linked
    drv = CanArmDriver(_host_bus(arm_process), arm_process.config.joint_infos(), feedback_timeout_s=0.05, own_bus=True)
    drv.open()
    drv.enable()
    foreign_torque_cycles = 0
    detected: list[object] = []
    try:
        deadline = time.monotonic()
        end = deadline + FOLLOW_S
        while time.monotonic() < end and not detected:
            deadline += 1e-3
            if (pause := deadline - time.monotonic()) > 0:
                time.sleep(pause)
            s = drv.read()
            if s.states[0] is DriveState.ENABLED and abs(s.tau_nm[0]) > 1.0:  # the host sends 0 Nm
                foreign_torque_cycles += 1
            detected = [e for e in s.events if isinstance(e, Foreign)]
            drv.write([0.0, 0.0])
        drv.estop(1)
    finally:
        drv.close()
        out, err = follower.communicate(timeout=30)
    assert follower.returncode == 0, err[-2000:]
    assert json.loads(out.strip().splitlines()[-1])["sent"] > 0
    # its command latched with the host's seq shows as a torque mismatch; one latched ahead of the
    # host's newest, as a foreign echo: either at the first FEEDBACK that carries it
    assert detected and isinstance(detected[0], CommandMismatch | ForeignCommand), "the follower took control unseen"
    assert foreign_torque_cycles <= 2  # cycles whose FEEDBACK showed its torque, the detecting one included
    arm_process.stop()


# ---------------------------------------------------------------- the follower (run as a script)


def _follow(endpoint: str, tls: TlsFiles) -> subprocess.Popen[str]:
    argv = [sys.executable, __file__, "--connect", endpoint, "--seconds", str(FOLLOW_S)]
    argv += ["--tls-ca", str(tls.ca), "--tls-cert", str(tls.certificate), "--tls-key", str(tls.private_key)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}  # ``tests`` importable
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _follower_main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--tls-ca")
    p.add_argument("--tls-cert")
    p.add_argument("--tls-key")
    a = p.parse_args()
    bus = ZenohBus(
        "hil0", connect=[a.connect], tls=TlsFiles(Path(a.tls_ca), Path(a.tls_cert), Path(a.tls_key), DRIVES_CN)
    )
    sent, guess, ready = 0, 0, False
    deadline = time.monotonic() + a.seconds
    last_s = math.inf  # when it last followed an answer: it ends 0.5 s after the host goes quiet
    try:
        while time.monotonic() < min(deadline, last_s + 0.5):
            msg = bus.recv(0.05)
            if msg is None or msg.arbitration_id != FEEDBACK_BASE + 1:
                if msg is not None and not ready:  # the drives' frames reach it: linked
                    ready = True
                    print("ready", flush=True)
                continue
            nxt = ((msg.data[0] >> 3) + 1) & 0x1F
            bus.send(message(Command(1, -40.0, True, False, (guess << 5) | nxt)))  # upper 3 bits: a guess
            guess, sent, last_s = (guess + 1) & 0x7, sent + 1, time.monotonic()
    finally:
        bus.shutdown()
    print(json.dumps({"sent": sent}), flush=True)


if __name__ == "__main__":
    _follower_main()
