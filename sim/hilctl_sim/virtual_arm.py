"""The virtual arm: the MuJoCo plant plus one emulated joint drive per joint, on a python-can bus.

It is a drive emulator, not a driver shortcut: the host reaches it only through CAN frames.

- Lock-step (in-process, simulated time): ``handle_frames()`` runs whenever the host's end of the
  copy-free bus finds its inbox empty (commands are stored, SYNC latches them and answers with
  FEEDBACK of the current state at once); ``advance()`` steps physics by one host period, called by
  the loop's lock-step timer. Nothing moves simulated time but ``advance()``, so the enable
  handshake leaves the arm at its q0, at rest, at t = 0.
- Realtime (``run_realtime(stop)``, e.g. its own process on the Zenoh bus): physics at its
  timestep paced by absolute deadlines on the monotonic clock; a receive thread handles each
  frame as it arrives (a SYNC is answered at once, not after the physics' next step).

The paper's torque disturbance (Gaussian, from a start time) is added after the drives'
saturation: tau_plant = sat(tau) + w.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import Annotated

import can
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hilctl.config.plant import DEFAULT_TIMESTEP_S, GaussianTorqueNoise, TwoLinkModelConfig, steps_per_period
from hilctl.control.model import TwoLinkParams
from hilctl_drivers.base import DriveState, JointInfo
from hilctl_drivers.bus import send_all
from hilctl_drivers.codec import (
    COMMAND_BASE,
    SYNC_ID,
    Decoder,
    Estop,
    Feedback,
    FeedbackEncoder,
    Frame,
    Session,
    message,
    messages,
)
from hilctl_sim.drive import DriveConfig, JointDrive
from hilctl_sim.faults import FaultConfig, FaultInjector
from hilctl_sim.plant import MujocoArm
from hilctl_sim.truth import ArmTruth, TruthRecorder


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


#: how often the receive thread of ``run_realtime`` looks at its stop flags while the bus is quiet
RECEIVE_POLL_S = 0.05


class VirtualArmConfig(_Model):
    """Everything the virtual arm needs; the profile's plant section."""

    # true plant parameters, before the scales
    true_model: TwoLinkModelConfig = TwoLinkModelConfig()
    # the paper's non-ideal case scales every mass and length by 1.5
    mass_scale: float = Field(1.0, gt=0)
    length_scale: float = Field(1.0, gt=0)
    # initial joint positions (rad), one per joint
    q0_rad: tuple[float, ...] = (0.0, 0.0)
    # host period: lock-step ``service()`` advances this much simulated time
    period_s: float = Field(1e-3, gt=0)
    # physics timestep (RK4); the period must be a whole number of steps
    timestep_s: float = Field(DEFAULT_TIMESTEP_S, gt=0, le=0.01)
    # CAN node id of each joint's drive
    node_ids: tuple[int, ...] = (1, 2)
    # firmware of the drives (torque limit, watchdog, encoder noise, ...)
    drive: DriveConfig = DriveConfig()
    # each drive's own torque limit, one per node (an arm's joints rarely share one); None: every
    # drive uses ``drive.torque_limit_nm``
    torque_limits_nm: tuple[Annotated[float, Field(gt=0, le=327.0)], ...] | None = None
    # the paper's torque disturbance; None: none
    disturbance: GaussianTorqueNoise | None = None
    # seed of every random draw (noise, disturbance, faults): lock-step runs are reproducible
    seed: int = 0
    # faults to inject
    faults: FaultConfig = FaultConfig()
    # own-clock runs: falling further behind than this (the simulating process was descheduled)
    # pauses the simulation instead of bursting to catch up, so the drives' watchdogs judge the
    # host only over time the arm really ran; shorter lags are caught up (time stays true).
    # None: half of what the drive watchdog leaves after one host period, at most 10 ms.
    max_lag_s: float | None = Field(None, gt=0, le=1.0)
    # where to save the ground truth (.npz) on ``close()``; None: do not record
    record_path: str | None = None

    @model_validator(mode="after")
    def _consistent(self) -> VirtualArmConfig:
        if len(self.node_ids) != 2:
            raise ValueError(f"node_ids: the plant has 2 joints, got {len(self.node_ids)} ids")
        if len(set(self.node_ids)) != len(self.node_ids) or not all(1 <= n <= 7 for n in self.node_ids):
            raise ValueError(f"node_ids must be distinct and in 1..7, got {self.node_ids}")
        if len(self.q0_rad) != len(self.node_ids):
            raise ValueError(f"q0_rad needs {len(self.node_ids)} values, got {len(self.q0_rad)}")
        if self.torque_limits_nm is not None and len(self.torque_limits_nm) != len(self.node_ids):
            raise ValueError(f"torque_limits_nm needs {len(self.node_ids)} values, got {len(self.torque_limits_nm)}")
        if self.lag_limit_s + self.period_s >= self.drive.watchdog_timeout_s:
            raise ValueError(
                f"max_lag_s ({self.lag_limit_s:g}) plus period_s ({self.period_s:g}) must stay "
                f"below drive.watchdog_timeout_s ({self.drive.watchdog_timeout_s:g}): caught up "
                "after such a lag, the drives would see the host silent that long"
            )
        if steps_per_period(self.period_s, self.timestep_s) is None:
            raise ValueError(f"period_s {self.period_s} must be a whole multiple of timestep_s {self.timestep_s}")
        return self

    @property
    def lag_limit_s(self) -> float:
        """``max_lag_s``, or its default for this period and drive watchdog."""
        if self.max_lag_s is not None:
            return self.max_lag_s
        return min(0.01, 0.5 * (self.drive.watchdog_timeout_s - self.period_s))

    @property
    def steps_per_period(self) -> int:
        return round(self.period_s / self.timestep_s)

    def plant_params(self) -> TwoLinkParams:
        return self.true_model.params().scaled(self.mass_scale, self.length_scale)

    def drive_configs(self) -> tuple[DriveConfig, ...]:
        """Each node's firmware: ``drive`` with that joint's torque limit."""
        if self.torque_limits_nm is None:
            return (self.drive,) * len(self.node_ids)
        return tuple(self.drive.model_copy(update={"torque_limit_nm": lim}) for lim in self.torque_limits_nm)

    def joint_infos(self) -> tuple[JointInfo, ...]:
        """What a host driver should be told about this arm's joints."""
        return tuple(
            JointInfo(f"joint{i + 1}", n, d.torque_limit_nm, -math.pi, math.pi)
            for i, (n, d) in enumerate(zip(self.node_ids, self.drive_configs()))
        )


class VirtualArm:
    """MuJoCo arm + drives on ``bus``. The caller owns the bus."""

    def __init__(self, config: VirtualArmConfig, bus: can.BusABC) -> None:
        self.config = config
        self._bus = bus
        self.arm = MujocoArm(config.plant_params(), config.timestep_s)
        self.arm.reset(np.array(config.q0_rad, dtype=np.float64))
        seeds = np.random.SeedSequence(config.seed).spawn(len(config.node_ids) + 2)
        firmware = config.drive_configs()
        self.drives = [JointDrive(n, d, np.random.default_rng(s)) for n, d, s in zip(config.node_ids, firmware, seeds)]
        self._by_node = {d.node: d for d in self.drives}
        self._dist_rng = np.random.default_rng(seeds[-2])
        self.faults = FaultInjector(config.faults, int(seeds[-1].generate_state(1)[0]))
        self.decoder = Decoder(config.node_ids)
        self._by_command_id = {COMMAND_BASE + d.node: d for d in self.drives}
        self._feedback = FeedbackEncoder(config.node_ids)
        self._tau_drive = np.zeros(len(self.drives))
        self._tau_dist = np.zeros(len(self.drives))
        self._tau_plant = np.zeros(len(self.drives))
        self._steps = config.steps_per_period
        self._qvel = self.arm.data.qvel  # views of MjData's buffers, bound once
        self._qpos = self.arm.data.qpos
        self._recorder = TruthRecorder(len(self.drives)) if config.record_path else None
        self.syncs = 0
        self.overruns = 0
        # the plant's state at the last SYNC: what that SYNC's feedback reports (ground truth)
        self.sampled_q_rad = np.array(config.q0_rad, dtype=np.float64)
        self.sampled_qdot_rad_s = np.zeros(len(self.drives))

    # ------------------------------------------------------------------ time and truth

    def time_ns(self) -> int:
        """Simulated time in ns: the lock-step clock a host driver can use."""
        return round(self.arm.time_s * 1e9)

    def truth(self) -> ArmTruth:
        return ArmTruth(
            self.arm.time_s,
            self.arm.q,
            self.arm.qdot,
            self._tau_drive.copy(),
            self._tau_dist.copy(),
            tuple(d.state for d in self.drives),
        )

    @property
    def states(self) -> tuple[DriveState, ...]:
        return tuple(d.state for d in self.drives)

    # ------------------------------------------------------------------ frames

    def _send(self, frames: list[Frame], t_s: float) -> None:
        """Frames of this instant through the silent-drive and frame faults, as one batch."""
        faults = self.faults
        if not faults.touches_tx:
            if frames:
                send_all(self._bus, messages(frames))
            return
        out = []
        for frame in frames:
            node = getattr(frame, "node", None)
            if node is not None and faults.silent(node, t_s):
                continue
            msg = faults.filter(message(frame), "tx", t_s)
            if msg is not None:
                out.append(msg)
        out += faults.due("tx", t_s)
        if out:
            send_all(self._bus, out)

    def _on_message(self, msg: can.Message, t_s: float) -> None:
        passed = self.faults.filter(msg, "rx", t_s)
        if passed is not None:
            self._on_frame(passed, t_s)

    def _on_frame(self, msg: can.Message, t_s: float) -> None:
        drive = self._by_command_id.get(msg.arbitration_id)
        if drive is not None and not msg.is_extended_id:  # the hot path: no frame object
            if drive.state is not DriveState.ENABLED:
                self.decoder.reset_seq(drive.node)  # a re-arming drive accepts a restarted host's seq
            values = self.decoder.command(drive.node, msg.data)
            if values is not None:
                drive.on_command(values, t_s)
            return
        if msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
            if self.decoder.sync(msg.data) is not None:
                self._on_sync(t_s)
            return
        frame = self.decoder.decode(msg.arbitration_id, msg.data, extended=msg.is_extended_id)
        if isinstance(frame, Estop):
            for d in self.drives:
                d.on_estop(t_s)
        elif isinstance(frame, Session):
            self._by_node[frame.node].on_session(frame, t_s)

    def _on_sync(self, t_s: float) -> None:
        self.syncs += 1
        q, qd = self._qpos, self._qvel
        self.sampled_q_rad[:] = q
        self.sampled_qdot_rad_s[:] = qd
        qs, qds = q.tolist(), qd.tolist()
        faults = self.faults
        if faults.touches_position:
            position = faults.position
            qs = [position(d.node, t_s, qs[i]) for i, d in enumerate(self.drives)]
        rows = [d.on_sync(t_s, qs[i], qds[i]) for i, d in enumerate(self.drives)]
        anchors = [d.anchor for d in self.drives if d.anchor is not None]  # each ahead of its FEEDBACK
        if faults.touches_tx:  # frame faults act on frames
            self._flush(t_s, [*anchors, *(Feedback(d.node, *row) for d, row in zip(self.drives, rows))])
            return
        out = self._feedback.encode(rows)
        if anchors:
            out = messages(anchors) + out
        queued = self._queued()
        if queued:
            out += messages(queued)
        send_all(self._bus, out)

    def _queued(self) -> list[Frame]:
        """What the drives queued (EMCY, STATUS, HEARTBEAT), taken out of their outboxes."""
        out: list[Frame] = []
        for d in self.drives:
            if d.outbox:
                out += d.outbox
                d.outbox.clear()
        return out

    def _flush(self, t_s: float, frames: list[Frame] | None = None) -> None:
        """Send ``frames`` and whatever the drives queued, if anything."""
        out = self._queued()
        if frames:
            out = frames + out
        if out or self.faults.touches_tx:  # delayed frames may fall due
            self._send(out, t_s)

    def _drain(self, t_s: float) -> None:
        faults = self.faults
        handle = self._on_frame
        if faults.touches_rx:
            for delayed in faults.due("rx", t_s):
                self._on_frame(delayed, t_s)
            handle = self._on_message
        recv = self._bus.recv
        while (msg := recv(0.0)) is not None:
            handle(msg, t_s)

    # ------------------------------------------------------------------ physics

    def _step(self) -> None:
        t = self.arm.time_s
        faults = self.faults
        if t >= faults.next_drive_fault_s:
            for node, code in faults.drive_faults_due(t):
                self._by_node[node].inject_fault(code, t)
        qd = self._qvel.tolist()
        self._tau_drive[:] = [d.torque(t, qd[i]) for i, d in enumerate(self.drives)]
        dist = self.config.disturbance
        if dist is not None and dist.active and t >= dist.start_s:
            w = self._dist_rng.normal(dist.mean_nm, math.sqrt(dist.variance_nm2), len(self.drives))
            self._tau_dist[:] = dist.factor * w
            np.add(self._tau_drive, self._tau_dist, out=self._tau_plant)
            self.arm.step(self._tau_plant)
        else:  # no disturbance (yet): the drives' torque is the plant's
            self.arm.step(self._tau_drive)
        if self._recorder is not None:
            self._recorder.append(self.truth(), time.monotonic_ns())
        self._flush(t)

    # ------------------------------------------------------------------ clocks

    def handle_frames(self) -> None:
        """Lock-step: handle every frame that has arrived, at the current simulated time."""
        self._drain(self.arm.time_s)

    def advance(self) -> None:
        """Lock-step: step physics by one host period (the drives' firmware runs every step)."""
        for _ in range(self._steps):
            self._step()

    def run_realtime(self, stop: threading.Event) -> None:
        """Own clock: physics one timestep per absolute deadline; every frame answered on arrival.

        A receive thread blocks on the bus and handles each frame as it lands (a SYNC latches,
        samples and replies at once), so an answer never waits for the physics loop's next turn;
        the physics thread sleeps to its deadline and steps. One lock keeps a frame and a step
        apart: a SYNC waits at most for one step in progress (tens of microseconds).

        The joints are held at ``q0_rad`` until the first SYNC, so the arm does not fall under
        gravity while the host is still connecting (a real arm sits on its brakes); the drives'
        firmware (heartbeats, status) runs all the while.

        If the process falls more than ``max_lag_s`` behind (descheduled, suspended), the deadline
        grid restarts from now instead of bursting to catch up (counted in ``overruns``): simulated
        time pauses with the process. Bursting would step the drives through the stall in a blink
        with the host's commands of that time all handled before it, so a drive watchdog would see
        the host silent for the whole stall and trip on the simulator's hiccup.
        """
        dt, max_lag = self.config.timestep_s, self.config.lag_limit_s
        q0 = np.array(self.config.q0_rad, dtype=np.float64)
        zero = np.zeros_like(q0)
        lock = threading.Lock()
        done = threading.Event()
        rx = threading.Thread(target=self._receive, args=(stop, done, lock), name="arm-rx", daemon=True)
        rx.start()
        try:
            deadline = time.monotonic()
            while not stop.is_set() and rx.is_alive():
                deadline += dt
                delay = deadline - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                with lock:
                    t = self.arm.time_s
                    if self.faults.touches_rx:
                        for msg in self.faults.due("rx", t):
                            self._on_frame(msg, t)
                    self._step()
                    if not self.syncs:  # brakes on until the host's first SYNC: no fall while it connects
                        self.arm.set_state(q0, zero)
                if time.monotonic() - deadline > max_lag:
                    self.overruns += 1
                    deadline = time.monotonic()
        finally:
            done.set()
            rx.join()

    def _receive(self, stop: threading.Event, done: threading.Event, lock: threading.Lock) -> None:
        """The receive thread of ``run_realtime``: each frame handled the moment it arrives."""
        recv = self._bus.recv
        while not (stop.is_set() or done.is_set()):
            msg = recv(RECEIVE_POLL_S)
            if msg is not None:
                with lock:
                    self._on_message(msg, self.arm.time_s)

    def close(self) -> None:
        """Save the ground truth if asked (idempotent); the bus stays the caller's."""
        if self._recorder is not None and self.config.record_path:
            recorder, self._recorder = self._recorder, None
            try:
                recorder.save(self.config.record_path)
            except OSError as exc:  # disk full: one line; the atomic save left no partial file
                print(f"virtual arm: ground truth not saved to {self.config.record_path}: {exc}", file=sys.stderr)
