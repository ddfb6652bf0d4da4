"""The virtual arm behind the bus, as ``ArmLink`` backends: in-process on simulated time, or in its own process.

- ``sim-in-process``: the arm shares the daemon's thread on a copy-free ``InProcessBus``. It answers
  a SYNC inside the host's first ``recv`` and moves only when the loop's ``LockstepTimer`` waits:
  simulated time is the only clock (supervision, stamps, the log), so runs are deterministic and a
  stalled process changes nothing but wall time.
- ``sim-own-process``: ``python -m hilctl_sim.arm_process`` on its own realtime clock, on the bus
  ``link.bus`` names: ``unix`` (default), the kernel-socket virtual CAN bus in a 0700 directory of
  the deployment, each side admitting only the other's pid; or ``zenoh``, the arm listening on
  ``link.listen`` (or a free loopback port) with mutual TLS (a CA per deployment), the transport
  of a remote arm. With ``realtime.sched_fifo`` the arm runs SCHED_FIFO one priority above the
  loop (it stands for drive firmware). The arm saves its ground truth (monotonic stamps) next to
  the log when it stops.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import can

from hilctl.exceptions import DriverError
from hilctl.lifetime import private_dir as private_dir_for
from hilctl.lifetime import remove_private_dir
from hilctl_drivers.base import DriveState
from hilctl_drivers.bus import open_bus
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.link import BusLink, LinkContext, Truth
from hilctl_drivers.timer import CycleTimer, LockstepTimer
from hilctl_drivers.tls import LOOPBACK_NAMES, TlsFiles, create_deployment_credentials, tls_arguments
from hilctl_sim import firmware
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
        host.pump_idle = not self.arm.idle_without_frames  # a quiet cycle's drain then costs no call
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
    """The virtual arm as its own process on a cross-process CAN bus, paced by its own clock.

    Everything private to the deployment (the unix bus's directory, or the Zenoh bus's CA and
    keys, and the arm's config) lives in a 0700 directory that ``close`` removes: only this daemon
    commands the arm and only the arm's feedback is heard. A cycle's COMMANDs ride with the next
    SYNC: one datagram (or Zenoh sample), one wake-up of the arm's receive thread.
    """

    coalesce_commands = True

    def __init__(self, bus: can.BusABC, proc: subprocess.Popen[bytes], private_dir: Path, auth: str) -> None:
        super().__init__(bus)
        self._proc = proc
        self._private_dir = private_dir
        self._auth = auth

    @classmethod
    def open(cls, profile: Profile, context: LinkContext) -> OwnProcessSimLink:
        link = profile.link
        assert isinstance(link, SimOwnProcessLinkConfig)
        firmware.warm_up()  # a cold numba cache compiles here, not inside the arm's start timeout
        private_dir = private_dir_for()  # 0700, swept by the next run if left
        try:
            cfg_file = private_dir / "arm.json"
            cfg = virtual_arm_config(profile, record_path=str(context.out_dir / f"{context.deployment_id}.truth.npz"))
            cfg_file.write_text(cfg.model_dump_json())
            argv = [sys.executable, "-m", "hilctl_sim.arm_process", "--config", str(cfg_file)]
            argv += ["--host-pid", str(os.getpid()), "--private-dir", str(private_dir), *_firmware_priority(profile)]
            if link.bus == "unix":
                channel_dir = private_dir / link.channel
                channel_dir.mkdir(mode=0o700)
                argv += ["--unix-channel", str(channel_dir)]
                auth = "peer credentials"
            else:
                connect, zenoh_args, host_tls = _zenoh_side(link, private_dir)
                argv += ["--channel", link.channel, *zenoh_args]
                auth = "mtls"
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=None,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        except BaseException:
            remove_private_dir(private_dir)
            raise
        try:
            if link.bus == "unix":  # only the arm process may send to the daemon's socket
                bus = open_bus("unix", str(channel_dir), members=[proc.pid])
            else:
                bus = open_bus("zenoh", link.channel, connect=connect, role="host", tls=host_tls)
        except BaseException:
            _stop_process(proc)
            remove_private_dir(private_dir)
            raise
        self = cls(bus, proc, private_dir, auth)
        try:
            _await_heartbeat(bus, proc, ARM_START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise
        return self

    def info(self) -> dict[str, object]:
        return {"arm_pid": self._proc.pid, "bus_auth": self._auth}

    def _close(self) -> None:
        try:
            self.bus.shutdown()
        finally:
            _stop_process(self._proc)
            remove_private_dir(self._private_dir)


def _firmware_priority(profile: Profile) -> list[str]:
    """The arm's SCHED_FIFO priority: one above the loop's, so a SYNC is answered before the loop
    runs on (none when the profile keeps the loop at normal priority); and the loop's CPUs when
    the profile pins it, so a CPU that stalls (a VM's vCPU descheduled) stops host and arm alike
    and the arm's simulated time pauses with the host (docs/profiles.md, "realtime")."""
    rt = profile.realtime
    argv = ["--sched-fifo", str(min(rt.priority + 1, 99))] if rt.sched_fifo else []
    if rt.cpu_affinity is not None:
        argv += ["--cpu-affinity", ",".join(str(c) for c in rt.cpu_affinity)]
    return argv


def _zenoh_side(link: SimOwnProcessLinkConfig, private_dir: Path) -> tuple[list[str], list[str], TlsFiles]:
    """The Zenoh bus: where the daemon connects, the arm's arguments and the daemon's credentials."""
    from hilctl_drivers.zenoh_bus import free_loopback_endpoint  # zenoh only for this bus

    listen = list(link.listen) if link.listen is not None else [free_loopback_endpoint("tls")]
    creds = create_deployment_credentials(private_dir / "tls", names=_listen_names(listen))
    arm_args = list(tls_arguments(creds.drives))
    for endpoint in listen:
        arm_args += ["--zenoh-listen", endpoint]
    return [listen[0]], arm_args, creds.host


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
