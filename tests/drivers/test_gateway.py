"""The CAN <-> Zenoh gateway: a local bus (here ``virtual``; socketcan on a real arm) reached over Zenoh."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from collections.abc import Iterator

import can
import numpy as np
import pytest

from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.gateway import bridge, main
from hilctl_drivers.zenoh_bus import ZenohBus
from hilctl_sim.virtual_arm import VirtualArm, VirtualArmConfig


@pytest.fixture
def gateway(
    endpoint: str, request: pytest.FixtureRequest
) -> Iterator[tuple[can.BusABC, can.BusABC, list[tuple[int, int]]]]:
    """(device bus on the local CAN, client bus on Zenoh); a bridge runs in between."""
    channel = f"gw-{request.node.name}"
    local = can.Bus(interface="virtual", channel=channel)
    device = can.Bus(interface="virtual", channel=channel)
    remote = ZenohBus("hil0", listen=[endpoint], role="drives")
    client = ZenohBus("hil0", connect=[endpoint])
    stop = threading.Event()
    counts: list[tuple[int, int]] = []
    t = threading.Thread(target=lambda: counts.append(bridge(local, remote, stop, poll_s=0.01)))
    t.start()
    try:
        for _ in range(100):  # wait until the Zenoh peers are linked
            client.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
            if device.recv(0.05) is not None:
                break
        while device.recv(0.05) is not None:
            pass
        yield device, client, counts
    finally:
        stop.set()
        t.join(5)
        for b in (client, remote, device, local):
            b.shutdown()


def test_frames_cross_the_gateway_both_ways(gateway: tuple[can.BusABC, can.BusABC, list[tuple[int, int]]]) -> None:
    device, client, _ = gateway
    client.send(can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False))
    got = device.recv(2.0)
    assert got is not None and got.arbitration_id == 0x201 and bytes(got.data) == bytes(range(8))
    device.send(can.Message(arbitration_id=0x181, data=b"\xaa" * 8, is_extended_id=False))
    back = client.recv(2.0)
    assert back is not None and back.arbitration_id == 0x181 and bytes(back.data) == b"\xaa" * 8
    assert client.recv(0.1) is None  # nothing looped back


def test_driver_runs_an_arm_behind_the_gateway(gateway: tuple[can.BusABC, can.BusABC, list[tuple[int, int]]]) -> None:
    device, client, _counts = gateway
    cfg = VirtualArmConfig(drive={"watchdog_timeout_s": 0.5})
    arm = VirtualArm(cfg, device)
    stop = threading.Event()
    t = threading.Thread(target=arm.run_realtime, args=(stop,))
    t.start()
    try:
        drv = CanArmDriver(client, cfg.joint_infos(), feedback_timeout_s=0.1)
        drv.open()
        drv.enable()
        fresh = 0
        for _ in range(100):
            s = drv.read()
            fresh += int(s.fresh.all())
            drv.write(np.array([0.5, -0.5]))
        drv.close()
    finally:
        stop.set()
        t.join(5)
    assert fresh == 100
    assert arm.syncs >= 100


def test_gateway_main_runs_and_stops_on_sigterm(endpoint: str) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hilctl_drivers.gateway",
            "--interface",
            "virtual",
            "--channel",
            "gw-main",
            "--zenoh-listen",
            endpoint,
            "--no-auth",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stderr is not None
        assert "gateway:" in proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
        assert "stopped" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_gateway_main_reports_unavailable_bus(endpoint: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--interface", "no-such-interface", "--channel", "x", "--zenoh-listen", endpoint, "--no-auth"]) == 1
    assert "not available" in capsys.readouterr().err
    assert main(["--interface", "virtual", "--channel", "x", "--no-auth"]) == 2


def test_gateway_main_refuses_an_open_bus_unless_told(endpoint: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--interface", "virtual", "--channel", "x", "--zenoh-listen", endpoint]) == 2
    assert "--tls-ca" in capsys.readouterr().err
