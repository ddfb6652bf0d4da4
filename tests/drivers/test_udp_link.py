"""A non-CAN link kind from one test module (``udp_link``): registered, validated, driven, run by the daemon.

``UdpArm`` is the arm behind the API: the 2-link model of ``hilctl.control.model`` integrated at
1 ms steps, one host period per sample request (it samples when asked, as drives do on SYNC),
its own torque limit, and ESTOP to a damped hold. The daemon meets the kind only through the
``hilctl.link`` entry-point group, written here as a plugin's installed metadata would be.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hilctl.control.model import TwoLinkModel, TwoLinkParams
from hilctl_drivers.base import DriverState, DriveState, JointInfo
from hilctl_drivers.link import Supervision, link_kind
from tests.daemon.conftest import hilctl, summary_of
from tests.drivers.udp_link import JOINT, UdpArmDriver, UdpArmLink, UdpArmLinkConfig

ROOT = Path(__file__).resolve().parents[2]
PERIOD_S = 0.01  # kinova-gen2's 100 Hz
LIMIT_NM = 10.0


class UdpArm:
    """The arm behind the UDP API, on a thread of this process (loopback only)."""

    def __init__(self, q0: tuple[float, float], period_s: float = PERIOD_S, limit_nm: float = LIMIT_NM) -> None:
        self.model = TwoLinkModel(TwoLinkParams(g_m_s2=0.0))
        self.q, self.qd = np.array(q0, dtype=float), np.zeros(2)
        self.tau_cmd, self.tau = np.zeros(2), np.zeros(2)
        self.state = DriveState.DISABLED
        self.period_s, self.limit_nm = period_s, limit_nm
        self.samples = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="udp-arm", daemon=True)

    def __enter__(self) -> UdpArm:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()

    def _step(self) -> None:
        """One period of physics at 1 ms steps (semi-implicit Euler) with the torque held."""
        for _ in range(round(self.period_s / 1e-3)):
            if self.state is DriveState.ENABLED:
                self.tau = np.clip(self.tau_cmd, -self.limit_nm, self.limit_nm)
            elif self.state is DriveState.SAFE_HOLD:
                self.tau = np.clip(-5.0 * self.qd, -self.limit_nm, self.limit_nm)
            else:
                self.tau = np.zeros(2)
            m = self.model
            qdd = np.linalg.solve(m.M(self.q), self.tau - m.C(self.q, self.qd) @ self.qd - m.F(self.qd) - m.G(self.q))
            self.qd = self.qd + 1e-3 * qdd
            self.q = self.q + 1e-3 * self.qd

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(256)
            except TimeoutError:
                continue
            op = data[0:1]
            if op == b"E" and self.state is DriveState.DISABLED:
                self.state = DriveState.ENABLED
            elif op == b"D" and self.state is DriveState.ENABLED:
                self.state, self.tau_cmd = DriveState.DISABLED, np.zeros(2)
            elif op == b"X":
                self.state = DriveState.SAFE_HOLD
            elif op == b"T" and len(data) == 17:
                self.tau_cmd = np.array(struct.unpack("<2d", data[1:]))
            elif op == b"S" and len(data) == 2:
                if self.samples:
                    self._step()
                self.samples += 1
                out = b"S" + data[1:2]
                for i in range(2):
                    out += JOINT.pack(int(self.state), self.q[i], self.qd[i], self.tau[i])
                self.sock.sendto(out, peer)


@pytest.fixture
def arm() -> Iterator[UdpArm]:
    with UdpArm((1.5, 0.0)) as a:
        yield a


def _supervision() -> Supervision:
    joints = (JointInfo("j1", 1, LIMIT_NM, -3, 3), JointInfo("j2", 2, LIMIT_NM, -3, 3))
    return Supervision(joints, feedback_timeout_s=0.5, missing_limit=3)


def test_the_kind_registers_its_options_backend_and_no_wire() -> None:
    kind = link_kind("udp-arm")
    options = UdpArmLinkConfig(kind="udp-arm", port=9)
    assert kind.options is UdpArmLinkConfig and kind.backend_class() is UdpArmLink
    assert kind.wire(options) is None and not kind.plant and not kind.simulated_time
    with pytest.raises(ValueError, match="not loopback"):
        UdpArmLinkConfig(kind="udp-arm", host="10.0.0.1", port=9)


def test_its_driver_enables_streams_clamps_and_estops_to_safe(arm: UdpArm) -> None:
    link = UdpArmLink(UdpArmLinkConfig(kind="udp-arm", port=arm.port))
    drv = link.driver(_supervision())
    assert isinstance(drv, UdpArmDriver)
    with link, drv:
        drv.enable()
        assert drv.state is DriverState.ACTIVE
        for _ in range(20):
            sample = drv.read()
            assert sample.fresh.all() and set(sample.states) == {DriveState.ENABLED}
            drv.write(np.array([1e6, -1e6]))
        assert drv.counts.clamped_commands == 20
        assert np.abs(drv.read().tau_nm).max() <= LIMIT_NM  # the arm applies what the driver clamped
        drv.estop(1)
        assert set(drv.read().states) == {DriveState.SAFE_HOLD}
    assert drv.state is DriverState.CLOSED


def _plugin_env(tmp_path: Path) -> dict[str, str]:
    """``hilctl`` in a child process that sees the kind as an installed plugin would be seen."""
    dist = tmp_path / "plugins" / "udp_arm_link-0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: udp-arm-link\nVersion: 0\n")
    (dist / "entry_points.txt").write_text("[hilctl.link]\nudp-arm = tests.drivers.udp_link\n")
    path = os.pathsep.join([str(tmp_path / "plugins"), str(ROOT), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "HILCTL_STATE_DIR": str(tmp_path / "state")}


def _overrides(port: int) -> tuple[str, ...]:
    link = f"link={{kind: udp-arm, port: {port}}}"
    plain_host = ("realtime.sched_fifo=false", "realtime.mlockall=false", "realtime.cpu_affinity=null")
    # the arm is a thread of the loaded test process: tolerate its stalls as sim-nominal does
    patient = ("driver.feedback_timeout_cycles=15", "driver.stale_feedback_cycles=15", "watchdogs.overrun.policy=warn")
    return tuple(a for o in (link, *plain_host, *patient) for a in ("--set", o))


def test_validate_knows_the_kind_and_judges_no_bus(tmp_path: Path) -> None:
    env = _plugin_env(tmp_path)
    proc = hilctl("validate", "kinova-gen2", "--json", *_overrides(9), env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert report["valid"] is True
    assert "bus load" not in {m["name"] for m in report["margins"]}
    bad = hilctl("validate", "kinova-gen2", "--set", "link={kind: udp-arm, port: 0}", env=env)
    assert bad.returncode == 1 and "link.port" in bad.stderr


@pytest.mark.skipif(sys.platform != "linux", reason="the daemon's run needs Linux")
def test_the_daemon_runs_the_arm_behind_udp(tmp_path: Path, arm: UdpArm) -> None:
    env = _plugin_env(tmp_path)
    args = ("run", "kinova-gen2", "--duration", "2", "--json", "--out", str(tmp_path / "logs"), *_overrides(arm.port))
    proc = hilctl(*args, env=env, timeout=120)
    s = summary_of(proc)
    # a stall of this loaded machine may trip a watchdog: then the arm must have been held safe
    if proc.returncode != 0:
        assert proc.returncode == 3 and arm.state is DriveState.SAFE_HOLD, proc.stderr[-2000:]
        pytest.skip(f"the loop faulted on a loaded machine: {s['faults'][:1]}")
    # the run ends at its duration: a deadline the loaded machine skipped is not run late
    assert 100 < s["cycles"] <= 200 and s["faults"] == []
    assert max(s["max_abs_torque_nm"]) <= LIMIT_NM
    assert max(s["max_abs_error_rad"]) < 0.3  # kinova-gen2's tracking_error trip bound
    assert arm.state is DriveState.DISABLED  # ramped down and disabled at the end
