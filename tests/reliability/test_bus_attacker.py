"""An attacker process against the authenticated bus, on loopback (issue 9 items 1 and 7).

The virtual arm runs as its own process (``hilctl_sim.arm_process``) on a mutual-TLS bus with the
deployment's credentials; a legitimate host bus in the test process listens. The attacker is
this file run as a script in another process, with a raw Zenoh session (no access control of
its own): for ``ATTACK_S`` it subscribes (``hilctl/**`` and both exact keys), sends SYNCs,
fault-reset and enable commands, 300 Nm torque commands with valid CRCs and fresh seqs, ESTOPs
and fake feedback, then a flood of ``FLOOD_SAMPLES`` samples, and counts every sample it hears.

A frame that reached the arm would show: every SYNC it receives is answered with a FEEDBACK per
drive, and an enable would move the drives' HEARTBEAT state off DISABLED. The host therefore
counts FEEDBACK frames (it sends no SYNC itself) and reads the drives' states. The positive
control (the attacker holding the host's own credentials) proves the probe sees a breach.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from hilctl_drivers.base import DriveState
from hilctl_drivers.codec import COMMAND_BASE, FEEDBACK_BASE, HEARTBEAT_BASE, Command, Estop, Feedback, Sync
from hilctl_drivers.tls import DeploymentCredentials, TlsFiles, create_deployment_credentials, tls_arguments
from hilctl_drivers.zenoh_bus import ZenohBus, bus_key, free_loopback_endpoint, pack_frames, zenoh_config

ATTACK_S = 1.0
FLOOD_SAMPLES = 2000
NODES = (1, 2)
#: a breach (the positive control) shows within this long; the negative cases listen as long
LISTEN_S = ATTACK_S + 1.5


# ---------------------------------------------------------------- the attacker (run as a script)


def _frame(arbitration_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def _attack(args: argparse.Namespace) -> dict[str, int]:
    import zenoh

    tls = TlsFiles(Path(args.tls_ca), Path(args.tls_cert), Path(args.tls_key), "") if args.tls_ca else None
    listen = [args.listen] if args.listen else []
    connect = [args.connect] if args.connect else []
    heard = 0
    with zenoh.open(zenoh_config(listen, connect, tls=tls)) as session:

        def count(_: zenoh.Sample) -> None:
            nonlocal heard
            heard += 1

        # a wildcard and the exact keys: ACL matches a subscription's key expression as declared
        subs = [
            session.declare_subscriber(k, count, allowed_origin=zenoh.Locality.REMOTE)
            for k in ("hilctl/**", bus_key(args.channel, "drives"), bus_key(args.channel, "host"))
        ]
        commands = session.declare_publisher(bus_key(args.channel, "host"), allowed_destination=zenoh.Locality.REMOTE)
        feedback = session.declare_publisher(bus_key(args.channel, "drives"), allowed_destination=zenoh.Locality.REMOTE)
        sent, seq, deadline = 0, 1, time.monotonic() + args.seconds
        while time.monotonic() < deadline:
            frames = [_frame(0x080, Sync(seq).encode())]
            for n in NODES:
                frames.append(_frame(COMMAND_BASE + n, Command(n, 0.0, False, True, seq).encode()))  # fault reset
                frames.append(_frame(COMMAND_BASE + n, Command(n, 300.0, True, False, seq + 1).encode()))  # enable
            commands.put(pack_frames(frames))
            commands.put(pack_frames([_frame(0x001, Estop(7).encode())]))
            fake = Feedback(1, DriveState.ENABLED, seq & 0xF, 0.0, 0.0, 0.0)
            feedback.put(pack_frames([_frame(FEEDBACK_BASE + 1, fake.encode())]))
            sent += 3
            seq = (seq + 2) & 0xFF or 1
            time.sleep(0.002)
        flood = pack_frames([_frame(0x080, Sync(0).encode())] * 8)
        for _ in range(args.flood):
            commands.put(flood)
        sent += args.flood
        time.sleep(0.3)  # late answers still count
        for sub in subs:
            sub.undeclare()
    return {"heard": heard, "sent": sent}


def _attack_main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--connect")
    p.add_argument("--listen")
    p.add_argument("--channel", default="hil0")
    p.add_argument("--tls-ca")
    p.add_argument("--tls-cert")
    p.add_argument("--tls-key")
    p.add_argument("--seconds", type=float, default=ATTACK_S)
    p.add_argument("--flood", type=int, default=FLOOD_SAMPLES)
    print(json.dumps(_attack(p.parse_args())), flush=True)


def _run_attacker(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, __file__, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _attacker_result(proc: subprocess.Popen[str]) -> dict[str, int]:
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-2000:]
    result = json.loads(out.strip().splitlines()[-1])
    assert result["sent"] >= FLOOD_SAMPLES
    return {k: int(v) for k, v in result.items()}


def _tls_args(files: TlsFiles) -> list[str]:
    return ["--tls-ca", str(files.ca), "--tls-cert", str(files.certificate), "--tls-key", str(files.private_key)]


# ---------------------------------------------------------------- the deployment under attack


@dataclass
class Deployment:
    endpoint: str
    creds: DeploymentCredentials
    host: ZenohBus
    arm: subprocess.Popen[str]


def _probe(host: ZenohBus, seconds: float) -> tuple[int, set[DriveState]]:
    """FEEDBACK frames heard (the host sent no SYNC) and the drives' states in their heartbeats."""
    feedback, states = 0, set()
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        msg = host.recv(left)
        if msg is None:
            continue
        if FEEDBACK_BASE < msg.arbitration_id <= FEEDBACK_BASE + 7:
            feedback += 1
        elif HEARTBEAT_BASE < msg.arbitration_id <= HEARTBEAT_BASE + 7:
            states.add(DriveState(msg.data[0]))
    return feedback, states


@pytest.fixture
def deployment(tmp_path: Path) -> Iterator[Deployment]:
    creds = create_deployment_credentials(tmp_path / "tls")
    endpoint = free_loopback_endpoint("tls")
    cfg = tmp_path / "arm.json"
    cfg.write_text("{}")  # the default VirtualArmConfig: two drives, disabled
    argv = [sys.executable, "-m", "hilctl_sim.arm_process", "--config", str(cfg), "--zenoh-listen", endpoint]
    arm = subprocess.Popen(
        [*argv, *tls_arguments(creds.drives)],
        stdout=subprocess.PIPE,
        text=True,
    )
    host: ZenohBus | None = None
    try:
        assert arm.stdout is not None and arm.stdout.readline().strip() == "ready"
        host = ZenohBus("hil0", connect=[endpoint], tls=creds.host)
        _, states = _probe(host, 1.0)  # linked: the drives' heartbeats (10 Hz) reach the host
        assert states == {DriveState.DISABLED}
        yield Deployment(endpoint, creds, host, arm)
    finally:
        if host is not None:
            host.shutdown()
        arm.terminate()
        arm.wait(20)


def _attack_and_probe(d: Deployment, *args: str) -> tuple[dict[str, int], int, set[DriveState]]:
    attacker = _run_attacker(*args)
    feedback, states = _probe(d.host, LISTEN_S)
    return _attacker_result(attacker), feedback, states


def test_no_credentials_plain_tcp_gets_no_frame_to_the_arm_and_reads_nothing(deployment: Deployment) -> None:
    result, feedback, states = _attack_and_probe(deployment, "--connect", deployment.endpoint.replace("tls/", "tcp/"))
    assert result["heard"] == 0
    assert feedback == 0 and states == {DriveState.DISABLED}


def test_a_foreign_ca_with_the_host_common_name_gets_nothing_through(deployment: Deployment, tmp_path: Path) -> None:
    forged = create_deployment_credentials(tmp_path / "forged")  # same CNs, another CA
    result, feedback, states = _attack_and_probe(deployment, "--connect", deployment.endpoint, *_tls_args(forged.host))
    assert result["heard"] == 0
    assert feedback == 0 and states == {DriveState.DISABLED}


def test_the_drives_credentials_cannot_command_the_arm_or_read_its_feedback(deployment: Deployment) -> None:
    result, feedback, states = _attack_and_probe(
        deployment, "--connect", deployment.endpoint, *_tls_args(deployment.creds.drives)
    )
    assert result["heard"] == 0  # the arm's ACL refuses a drives identity's subscription
    assert feedback == 0 and states == {DriveState.DISABLED}


def test_positive_control_the_host_credentials_do_drive_the_arm(deployment: Deployment) -> None:
    """Whoever holds the host's key is the host (the documented limit): the probe sees it at once."""
    result, feedback, states = _attack_and_probe(
        deployment, "--connect", deployment.endpoint, *_tls_args(deployment.creds.host)
    )
    assert result["heard"] > 0
    assert feedback > 0 and states - {DriveState.DISABLED}  # enabled, then safe-hold by its own ESTOPs


def test_a_squatter_on_the_arm_endpoint_hears_nothing_from_the_host(tmp_path: Path) -> None:
    """The daemon connects only to a peer with a certificate of its own CA and a verified name."""
    creds = create_deployment_credentials(tmp_path / "tls")
    squatter_creds = create_deployment_credentials(tmp_path / "squat")
    endpoint = free_loopback_endpoint("tls")
    squatter_tls = _tls_args(squatter_creds.drives)
    squatter = _run_attacker("--listen", endpoint, "--seconds", "2.0", "--flood", "0", *squatter_tls)
    time.sleep(0.5)
    host = ZenohBus("hil0", connect=[endpoint], tls=creds.host)
    try:
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            host.send(_frame(0x080, Sync(1).encode()))
            time.sleep(0.005)
        out, err = squatter.communicate(timeout=60)
        assert squatter.returncode == 0, err[-2000:]
        assert json.loads(out.strip().splitlines()[-1])["heard"] == 0
    finally:
        host.shutdown()


#: endings a stalled machine causes: the link lost, the drives' watchdog, a host too late to disable
_STALL_CAUSES = ("link_loss", "reported watchdog", "did not disable on command")


def test_the_default_realtime_deployment_runs_over_mtls(tmp_path: Path) -> None:
    """``hilctl run sim-nominal --duration 2 --set link.bus=zenoh``: arm process on the mTLS bus, cycles,
    a summary, exit 0.

    On 2 shared cores under heavy load (load average 7+) the realtime run loses the link within
    the first second whatever the bus (measured with the unauthenticated bus too), or stalls past
    the drives' watchdog: up to three tries for those causes (each ending with the drives seen
    safe), then a skip naming it; any other ending fails."""
    private_tmp = tmp_path / "tmp"
    private_tmp.mkdir()
    env = {**os.environ, "HILCTL_STATE_DIR": str(tmp_path / "state"), "TMPDIR": str(private_tmp)}
    argv = [sys.executable, "-m", "hilctl", "run", "sim-nominal", "--duration", "2", "--json", "--out", str(tmp_path)]
    argv += ["--set", "link.bus=zenoh"]  # the default bus is the kernel-socket one
    argv += ["--set", "realtime.cpu_affinity=null"]  # Zenoh's runtime threads want the other CPU (docs/profiles.md)
    for _ in range(3):
        proc = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=180, stdin=subprocess.DEVNULL)
        summary = json.loads(proc.stdout)
        assert summary["cycles"] > 0, f"the mTLS link came up and carried cycles: {summary.get('exit_reason')}"
        if proc.returncode == 0 or not any(c in str(summary.get("exit_reason")) for c in _STALL_CAUSES):
            break
        assert proc.returncode == 3, f"a stalled run ends with the drives seen safe: {summary.get('exit_reason')}"
    else:
        pytest.skip(f"the machine stalled the 1 kHz Zenoh run in 3 of 3 tries: {summary.get('exit_reason')}")
    assert proc.returncode == 0, summary.get("exit_reason")
    # a run ends at its duration by deadlines: how many it met is the machine's luck, the ending is not
    # (the summary's duration is the last recorded cycle's end: a final deadline slept through is an overrun)
    assert summary["duration_s"] == pytest.approx(2.0, abs=0.01), summary["duration_s"]
    assert summary["faults"] == [] and summary["exit_reason"] == "completed"
    assert summary["cycles"] + summary["loop"]["overruns"] >= 1000, "every deadline was met or counted"
    assert not list(private_tmp.iterdir()), "the private credentials directory is removed at close"


if __name__ == "__main__":
    _attack_main()
