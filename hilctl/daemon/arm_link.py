"""Open what sits behind the driver: a real bus, or a virtual arm in-process or in its own process.

The daemon gets back a bus and, for lockstep, the hook that steps the virtual arm after each SYNC;
the driver on top is the same ``CanArmDriver`` in every case.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from hilctl.config.profile import Profile
from hilctl.drivers.base import DriveState
from hilctl.drivers.bus import open_bus
from hilctl.exceptions import DriverError
from hilctl.sim.drive import DriveConfig
from hilctl.sim.virtual_arm import DisturbanceConfig, PlantConfig, VirtualArm, VirtualArmConfig

Truth = Callable[[], tuple[np.ndarray, np.ndarray]]


@dataclass
class ArmLink:
    """The host's bus plus, for an in-process virtual arm, its step hook and ground truth."""

    bus: can.BusABC
    after_sync: Callable[[], None] | None = None
    truth: Truth | None = None
    true_states: Callable[[], tuple[DriveState, ...]] | None = None
    arm_pid: int | None = None


def free_port() -> int:
    """A free TCP port on loopback (for the Zenoh bus of one deployment)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def virtual_arm_config(profile: Profile, record_path: str | None = None) -> VirtualArmConfig:
    """The virtual arm a sim profile describes: true plant, drives, noise, disturbance, faults."""
    sim = profile.sim
    if sim is None:
        raise ValueError("profile has no sim section")
    nominal = sim.true_model or profile.arm.model
    plant = PlantConfig(m1_kg=nominal.m1_kg, m2_kg=nominal.m2_kg, l1_m=nominal.l1_m, l2_m=nominal.l2_m,
                        viscous_nms=nominal.viscous_nms, g_m_s2=nominal.g_m_s2,
                        mass_scale=sim.mass_scale, length_scale=sim.length_scale)
    q0 = sim.q0_rad if sim.q0_rad is not None else tuple(profile.trajectory.sinusoid()(0.0)[0])
    joints = profile.arm.joints
    drive = DriveConfig(torque_limit_nm=min(j.torque_limit_nm for j in joints),
                        encoder_noise_rad=sim.sensor_noise.position_std_rad)
    dist = sim.disturbance
    disturbance = (DisturbanceConfig() if dist is None else
                   DisturbanceConfig(mean_nm=dist.mean_nm, variance_nm2=dist.variance_nm2, start_s=dist.start_s))
    return VirtualArmConfig(
        plant=plant, q0_rad=tuple(float(x) for x in q0), period_s=profile.deployment.period_s,
        node_ids=tuple(j.node_id for j in joints), drive=drive, disturbance=disturbance, seed=sim.seed,
        faults=sim.faults, record_path=record_path,
    )


def open_arm_link(profile: Profile, stack: ExitStack, deployment_id: str, out_dir: Path) -> ArmLink:
    """Open the bus (and start the virtual arm) the profile asks for; ``stack`` closes them."""
    bus_cfg = profile.driver.bus
    sim = profile.sim
    if sim is not None and sim.process == "in-process":
        channel = f"{bus_cfg.channel}-{deployment_id}"
        arm_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        stack.callback(arm_bus.shutdown)
        arm = VirtualArm(virtual_arm_config(profile), arm_bus)
        stack.callback(arm.close)
        host_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        stack.callback(host_bus.shutdown)

        def truth() -> tuple[np.ndarray, np.ndarray]:
            return arm.arm.data.qpos, arm.arm.data.qvel

        return ArmLink(host_bus, after_sync=arm.service, truth=truth, true_states=lambda: arm.states)
    if sim is not None:
        return _spawn_arm_process(profile, stack, deployment_id, out_dir)
    kwargs: dict[str, object] = {"bitrate": bus_cfg.bitrate, "fd": bus_cfg.fd}
    if bus_cfg.interface == "zenoh":
        kwargs = {"connect": list(bus_cfg.zenoh.connect), "listen": list(bus_cfg.zenoh.listen)}
    elif bus_cfg.interface == "socketcand":
        kwargs.update(host=bus_cfg.host, port=bus_cfg.port)
    bus = open_bus(bus_cfg.interface, bus_cfg.channel, **kwargs)
    stack.callback(bus.shutdown)
    return ArmLink(bus)


def _spawn_arm_process(profile: Profile, stack: ExitStack, deployment_id: str, out_dir: Path) -> ArmLink:
    """The virtual arm in its own process, listening on a fresh loopback port; the daemon connects."""
    sim = profile.sim
    assert sim is not None
    endpoint = sim.zenoh_listen[0] if sim.zenoh_listen else f"tcp/127.0.0.1:{free_port()}"
    truth_path = out_dir / f"{deployment_id}.truth.npz"
    cfg = virtual_arm_config(profile, record_path=str(truth_path))
    cfg_file = Path(tempfile.mkstemp(prefix=f"hilctl-arm-{deployment_id}-", suffix=".json")[1])
    cfg_file.write_text(cfg.model_dump_json())
    stack.callback(cfg_file.unlink, missing_ok=True)
    channel = profile.driver.bus.channel
    argv = [sys.executable, "-m", "hilctl.sim.arm_process", "--config", str(cfg_file),
            "--channel", channel, "--zenoh-listen", endpoint, "--host-pid", str(os.getpid())]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=None, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    stack.callback(_stop_process, proc)
    bus = open_bus("zenoh", channel, connect=[endpoint])
    stack.callback(bus.shutdown)
    _await_heartbeat(bus, proc, timeout_s=20.0)
    return ArmLink(bus, arm_pid=proc.pid)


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
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
