"""The virtual arm behind the bus, as ``ArmLink`` backends: in-process on simulated time, or in its own process.

- ``sim-in-process``: the arm shares the daemon's thread on a copy-free ``InProcessBus``. It answers
  a SYNC inside the host's first ``recv`` and moves only when the loop's ``LockstepTimer`` waits:
  simulated time is the only clock (supervision, stamps, the log), so runs are deterministic and a
  stalled process changes nothing but wall time.
- ``sim-own-process``: ``python -m hilctl_sim.arm_process`` on its own realtime clock, listening on
  ``link.listen`` (or a free loopback port), the daemon connecting over the Zenoh CAN bus with
  mutual TLS (a CA per deployment); the arm saves its ground truth (monotonic stamps) next to the
  log when it stops.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import can

from hilctl.exceptions import DriverError
from hilctl_drivers.base import DriveState
from hilctl_drivers.bus import open_bus
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.link import BusLink, LinkContext, Truth
from hilctl_drivers.timer import CycleTimer, LockstepTimer
from hilctl_drivers.tls import LOOPBACK_NAMES, create_deployment_credentials, tls_arguments
from hilctl_sim.drive import DriveConfig
from hilctl_sim.links import SimOwnProcessLinkConfig
from hilctl_sim.virtual_arm import VirtualArm, VirtualArmConfig

if TYPE_CHECKING:
    from hilctl.config.profile import Profile  # a type only: the link layer sits below the profile

ARM_START_TIMEOUT_S = 20.0


def virtual_arm_config(profile: Profile, record_path: str | None = None) -> VirtualArmConfig:
    """The virtual arm a sim profile describes: true plant, drives, noise, disturbance, faults."""
    sim = profile.sim
    if sim is None:
        raise ValueError("profile has no sim section")
    q0 = sim.q0_rad if sim.q0_rad is not None else tuple(profile.trajectory.sinusoid()(0.0)[0])
    joints = profile.arm.joints
    drive = DriveConfig(encoder_noise_rad=sim.sensor_noise.position_std_rad)
    return VirtualArmConfig(
        true_model=sim.true_model or profile.arm.model,
        mass_scale=sim.mass_scale,
        length_scale=sim.length_scale,
        q0_rad=tuple(float(x) for x in q0),
        period_s=profile.deployment.period_s,
        timestep_s=sim.timestep_s,
        node_ids=tuple(j.node_id for j in joints),
        drive=drive,
        torque_limits_nm=tuple(j.torque_limit_nm for j in joints),
        disturbance=sim.disturbance,
        seed=sim.seed,
        faults=sim.faults,
        record_path=record_path,
    )


class InProcessSimLink(BusLink):
    """The virtual arm in this process, on simulated time."""

    simulated = True
    coalesce_commands = True

    def __init__(self, arm_config: VirtualArmConfig, channel: str = "inproc") -> None:
        host, arm_bus = InProcessBus.pair(channel)
        super().__init__(host)
        self._arm_bus = arm_bus
        self.arm = VirtualArm(arm_config, arm_bus)
        host.pump = self.arm.handle_frames
        self._truth = Truth(self.arm.sampled_q_rad, self.arm.sampled_qdot_rad_s)

    @classmethod
    def open(cls, profile: Profile, context: LinkContext) -> InProcessSimLink:
        return cls(virtual_arm_config(profile), channel=context.deployment_id)

    def clock_ns(self) -> int:
        return self.arm.time_ns()

    def timer(self, period_s: float) -> CycleTimer:
        if abs(period_s - self.arm.config.period_s) > 1e-12:
            raise ValueError(f"the loop's period {period_s:g} s is not the arm's {self.arm.config.period_s:g} s")
        return LockstepTimer(period_s, advance=self.arm.advance)

    def truth(self) -> Truth:
        return self._truth

    def true_states(self) -> tuple[DriveState, ...]:
        return self.arm.states

    def _close(self) -> None:
        self.arm.close()
        self.bus.shutdown()
        self._arm_bus.shutdown()


class OwnProcessSimLink(BusLink):
    """The virtual arm as its own process on the Zenoh CAN bus, paced by its own clock.

    The bus is mutual TLS with a CA made for this deployment (``hilctl_drivers.tls``), kept with
    the arm's config in a 0700 directory that ``close`` removes: only this daemon commands the arm
    and only the arm's feedback is heard. A cycle's COMMANDs ride with the next SYNC: one Zenoh
    sample, one wake-up of the arm's receive thread.
    """

    coalesce_commands = True

    def __init__(self, bus: can.BusABC, proc: subprocess.Popen[bytes], private_dir: Path) -> None:
        super().__init__(bus)
        self._proc = proc
        self._private_dir = private_dir

    @classmethod
    def open(cls, profile: Profile, context: LinkContext) -> OwnProcessSimLink:
        link = profile.link
        assert isinstance(link, SimOwnProcessLinkConfig)
        from hilctl_drivers.zenoh_bus import free_loopback_endpoint  # zenoh only for this link

        listen = list(link.listen) if link.listen is not None else [free_loopback_endpoint("tls")]
        private_dir = Path(tempfile.mkdtemp(prefix=f"hilctl-{context.deployment_id}-"))  # 0700
        try:
            creds = create_deployment_credentials(private_dir / "tls", names=_listen_names(listen))
            cfg_file = private_dir / "arm.json"
            cfg = virtual_arm_config(profile, record_path=str(context.out_dir / f"{context.deployment_id}.truth.npz"))
            cfg_file.write_text(cfg.model_dump_json())
            argv = [sys.executable, "-m", "hilctl_sim.arm_process", "--config", str(cfg_file)]
            argv += ["--channel", link.channel, "--host-pid", str(os.getpid()), *tls_arguments(creds.drives)]
            for endpoint in listen:
                argv += ["--zenoh-listen", endpoint]
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=None,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        except BaseException:
            shutil.rmtree(private_dir, ignore_errors=True)
            raise
        try:
            bus = open_bus("zenoh", link.channel, connect=[listen[0]], role="host", tls=creds.host)
        except BaseException:
            _stop_process(proc)
            shutil.rmtree(private_dir, ignore_errors=True)
            raise
        self = cls(bus, proc, private_dir)
        try:
            _await_heartbeat(bus, proc, ARM_START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise
        return self

    def info(self) -> dict[str, object]:
        return {"arm_pid": self._proc.pid, "bus_auth": "mtls"}

    def _close(self) -> None:
        try:
            self.bus.shutdown()
        finally:
            _stop_process(self._proc)
            shutil.rmtree(self._private_dir, ignore_errors=True)


def _listen_names(listen: list[str]) -> tuple[str, ...]:
    """The names the arm's certificate must be valid for: loopback plus each listen endpoint's host."""
    hosts = (e.split("/", 1)[1].rsplit(":", 1)[0].strip("[]") for e in listen)
    return tuple(dict.fromkeys((*LOOPBACK_NAMES, *hosts)))


def _await_heartbeat(bus: can.BusABC, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    """The arm process is up once its drives' heartbeats (0x700 + n) reach us."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise DriverError(f"virtual arm process exited with status {proc.returncode} before it answered")
        msg = bus.recv(timeout=0.1)
        if msg is not None and 0x701 <= msg.arbitration_id <= 0x707:
            return
    raise DriverError(f"virtual arm process sent no heartbeat within {timeout_s:g} s")


def _stop_process(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM (the arm saves its truth), then SIGKILL after 10 s."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
