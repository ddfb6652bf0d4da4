"""The virtual arm: the MuJoCo plant plus one emulated joint drive per joint, on a python-can bus.

It is a drive emulator, not a driver shortcut: the host reaches it only through CAN frames.

- Lock-step (in-process, simulated time): ``handle_frames()`` runs whenever the host's end of the
  copy-free bus finds its inbox empty (commands are stored, SYNC latches them and answers with
  FEEDBACK of the current state at once); ``advance()`` steps physics by one host period, called by
  the loop's lock-step timer. Nothing moves simulated time but ``advance()``, so the enable
  handshake leaves the arm at its q0, at rest, at t = 0.
- Realtime (``run_realtime(stop)``, its own process on the kernel-socket or Zenoh bus): physics
  at its timestep paced by absolute deadlines on the monotonic clock, and between them every
  frame handled as it arrives (a SYNC is answered at once, not after the physics' next step), in
  one thread. On the kernel-socket bus, with no frame or position fault, a member's datagram is
  received into the firmware kernel's rows as it is (``struct can_frame``), handled and answered
  as one datagram within one compiled call (``firmware.serve_rows``): no Python on the feedback
  path. Frame faults keep the per-frame path (they see every frame).

Both run the same firmware kernels (``hilctl_sim.firmware``): one compiled call per received batch
(COMMANDs and SYNC: decoded, latched, sampled, FEEDBACK encoded) and one per physics step.

The paper's torque disturbance (Gaussian, from a start time) is added after the drives'
saturation: tau_plant = sat(tau) + w.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Annotated

import can
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hilctl.config.plant import DEFAULT_TIMESTEP_S, GaussianTorqueNoise, TwoLinkModelConfig, steps_per_period
from hilctl.control.model import TwoLinkParams
from hilctl_drivers.base import DriveState, JointInfo
from hilctl_drivers.bus import send_all
from hilctl_drivers.codec import Decoder, RejectReason
from hilctl_drivers.unix_bus import RowPort, port_error
from hilctl_sim import firmware as fw
from hilctl_sim.drive import DriveBank, DriveConfig
from hilctl_sim.faults import FaultConfig, FaultInjector, frame_kind
from hilctl_sim.plant import MujocoArm
from hilctl_sim.truth import ArmTruth, TruthRecorder


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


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


#: frames the realtime per-frame path (frame faults on) takes before it looks at the step's deadline
#: again: a flood cannot hold the physics (the raw path takes one datagram at a time)
DRAIN_FRAMES = 64
#: a physics step due this soon before the host's next SYNC is expected, or this soon after it, waits
#: until the after-window is over: the arm shares the host's CPU (pinned together) at a higher
#: priority, so a step then would hold the SYNC's answer or the host's reading of it
SYNC_QUIET_BEFORE_NS, SYNC_QUIET_AFTER_NS = 100_000, 200_000
#: the host's SYNCs are expected only while the last came within this many of its periods
SYNC_EXPECTED_PERIODS = 4
#: the kernel's reject counters, as the codec's ``Decoder`` names them
_REJECT_SLOTS = (
    (fw.CNT_BAD_CRC, RejectReason.BAD_CRC),
    (fw.CNT_STALE_SEQ, RejectReason.STALE_SEQ),
    (fw.CNT_WRONG_LENGTH, RejectReason.WRONG_LENGTH),
    (fw.CNT_BAD_VALUE, RejectReason.BAD_VALUE),
)


class VirtualArm:
    """MuJoCo arm + drives on ``bus``. The caller owns the bus."""

    def __init__(self, config: VirtualArmConfig, bus: can.BusABC) -> None:
        self.config = config
        self._bus = bus
        self.arm = MujocoArm(config.plant_params(), config.timestep_s)
        self.arm.reset(np.array(config.q0_rad, dtype=np.float64))
        seeds = np.random.SeedSequence(config.seed).spawn(len(config.node_ids) + 2)
        rngs = [np.random.default_rng(s) for s in seeds[: len(config.node_ids)]]
        #: seconds spent compiling or loading the firmware kernels in this process (once per process)
        self.firmware_warm_up_s = fw.warm_up()
        self._bank = DriveBank(config.node_ids, config.drive_configs(), rngs)
        self.drives = self._bank.drives
        self._by_node = {d.node: d for d in self.drives}
        self._dist_rng = np.random.default_rng(seeds[-2])
        self.faults = FaultInjector(config.faults, int(seeds[-1].generate_state(1)[0]))
        self._decoder = Decoder(config.node_ids)  # frames the kernel leaves to Python
        self._tau_drive = np.zeros(len(self.drives))
        self._tau_dist = np.zeros(len(self.drives))
        self._tau_plant = np.zeros(len(self.drives))
        self._steps = config.steps_per_period
        self._period_ns = round(config.period_s * 1e9)
        self._qvel = self.arm.data.qvel  # views of MjData's buffers, bound once
        self._qpos = self.arm.data.qpos
        self._recorder = TruthRecorder(len(self.drives)) if config.record_path else None
        self._states = self._bank.I[: len(self.drives), fw.I_STATE]  # a view: what the truth records
        dist = config.disturbance
        #: the disturbance's start (inf: none) and its normal draw's parameters, read once
        self._dist_start_s = dist.start_s if dist is not None and dist.active else math.inf
        self._dist_draw = (0.0, 0.0, 0.0) if dist is None else (dist.mean_nm, math.sqrt(dist.variance_nm2), dist.factor)
        self._recv_all: Callable[[], list[can.Message]] | None = getattr(bus, "recv_all", None)
        faults = self.faults
        #: no fault sees frames or positions: frames go to the kernel in batches (rows, when raw)
        self._no_frame_faults = not (faults.touches_rx or faults.touches_tx or faults.touches_position)
        #: the lock-step arm's inbox as rows, on a bus that offers them with no frame fault to pass
        self._recv_rows: Callable[[memoryview, float], int] | None = (
            getattr(bus, "recv_rows", None) if self._no_frame_faults and hasattr(bus, "send_rows") else None
        )
        self._raw_out = self._recv_rows is not None  # the frames leave as rows (``_send_rows``)
        self.overruns = 0
        # the plant's state at the last SYNC: what that SYNC's feedback reports (ground truth)
        self.sampled_q_rad = self._bank.F[:, fw.F_TRUE_Q]  # views: the kernel writes them
        self.sampled_qdot_rad_s = self._bank.F[:, fw.F_TRUE_QD]
        self.sampled_q_rad[:] = config.q0_rad
        self._qs = np.zeros(len(self.drives))  # the positions the encoders report under position faults
        self._scratch = np.zeros(fw.SCRATCH_WORDS, np.int64)  # serve_rows's system-call structures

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
            self.states,
        )

    @property
    def states(self) -> tuple[DriveState, ...]:
        return self._bank.states()

    @property
    def syncs(self) -> int:
        """SYNC frames answered."""
        return int(self._bank.cnt[fw.CNT_SYNCS])

    @property
    def decoder(self) -> Decoder:
        """The arm's frame counters: the codec's ``Decoder`` (frames the kernel leaves to Python) with
        the kernel's counts folded in."""
        cnt, dec = self._bank.cnt, self._decoder
        for slot, reason in _REJECT_SLOTS:
            if cnt[slot]:
                dec.rejected[reason] += int(cnt[slot])
                cnt[slot] = 0
        dec.accepted += int(cnt[fw.CNT_ACCEPTED])
        cnt[fw.CNT_ACCEPTED] = 0
        return dec

    # ------------------------------------------------------------------ frames

    def _send(self, msgs: list[can.Message], t_s: float) -> None:
        """Frames of this instant through the silent-drive and frame faults, as one batch."""
        faults = self.faults
        if not faults.touches_tx:
            if msgs:
                send_all(self._bus, msgs)
            return
        out = []
        for msg in msgs:
            node = frame_kind(msg.arbitration_id)[1]
            if node is not None and faults.silent(node, t_s):
                continue
            passed = faults.filter(msg, "tx", t_s)
            if passed is not None:
                out.append(passed)
        out += faults.due("tx", t_s)
        if out:
            send_all(self._bus, out)

    def _send_rows(self, t_s: float) -> None:
        """The out rows as they are, one datagram (the raw path: no frame faults, a bus with ``send_rows``;
        ``t_s`` unused: the signature of ``_flush``, which it stands in for)."""
        rows, n = self._bank.out_rows()
        if n:
            self._bus.send_rows(rows, n)  # type: ignore[attr-defined]

    def _flush(self, t_s: float) -> None:
        """The out rows as messages, through the frame faults."""
        out = self._bank.take_out()
        if out:
            self._send(out, t_s)

    def _kernel(self, n: int, t_s: float, chunk: Sequence[can.Message] | None, i: int | None = None) -> None:
        """Input rows ``0..n-1`` through the firmware kernel at ``t_s`` (Python decodes and counts what
        it leaves: other ids and kinds; ``chunk`` holds their messages, None: the rows came raw and
        answers leave raw), then the answers (FEEDBACK and what the drives queued) go out.

        :param i: the row where a call of the kernel on these rows stopped (None: none was made)."""
        bank, q, qd = self._bank, self._qpos, self._qvel
        handle, cnt, rows, I, F = fw.handle_frames, bank.cnt, bank.rows, bank.I, bank.F
        defer = self.faults.touches_position
        flush = self._flush if chunk is not None else self._send_rows
        if i is None:
            i = handle(rows, n, 0, t_s, q, qd, q, I, F, defer)
        while i < n:
            stop = cnt[fw.CNT_STOP]
            if stop == fw.STOP_PYTHON:
                m = chunk[i] if chunk is not None else bank.row_message(i, t_s)
                self._decoder.decode(m.arbitration_id, m.data, extended=m.is_extended_id)
                i += 1
            elif stop == fw.STOP_FLUSH:
                flush(t_s)
            elif stop == fw.STOP_NOISE:
                bank.refill_noise()
            else:  # STOP_POSITION: the encoders' reports through the position faults, then this SYNC
                position = self.faults.position
                self._qs[:] = [position(d.node, t_s, x) for d, x in zip(self.drives, q.tolist())]
                i = handle(rows, i + 1, i, t_s, q, qd, self._qs, I, F, False)
            if i < n:
                i = handle(rows, n, i, t_s, q, qd, q, I, F, defer)
        if cnt[fw.CNT_OUT]:
            flush(t_s)

    def _handle(self, msgs: Sequence[can.Message], t_s: float) -> None:
        """Handle ``msgs`` in order at ``t_s`` (``IN_ROWS`` at a time) and send the answers."""
        rows_in, size = self._bank.rows_in, fw.IN_ROWS
        if len(msgs) <= size:
            self._kernel(rows_in(msgs), t_s, msgs)
            return
        for lo in range(0, len(msgs), size):
            chunk = msgs[lo : lo + size]
            self._kernel(rows_in(chunk), t_s, chunk)

    def _receive(self, msgs: list[can.Message], t_s: float) -> None:
        """Frames that arrived, through the frame faults when there are any (each frame then on its
        own, answered before the next passes: the faults draw from one stream in arrival order)."""
        faults = self.faults
        if self._no_frame_faults:
            if msgs:
                self._handle(msgs, t_s)
            return
        if faults.touches_rx:
            for delayed in faults.due("rx", t_s):
                self._handle([delayed], t_s)
        for msg in msgs:
            passed = faults.filter(msg, "rx", t_s) if faults.touches_rx else msg
            if passed is not None:
                self._handle([passed], t_s)

    def _drain(self, t_s: float) -> None:
        """Every frame that has arrived, handled at ``t_s``: as rows straight into the kernel's input
        rows where the bus offers them (answers leave as rows), else as messages (a bus with
        ``recv_all`` hands them over at once)."""
        recv_rows = self._recv_rows
        if recv_rows is not None:
            view, bus = self._bank.rows_view, self._bus
            while True:
                n = recv_rows(view, 0.0)
                if n:
                    self._kernel(n, t_s, None)
                elif bus.pending_frames:  # type: ignore[attr-defined]
                    msg = bus.recv(0.0)  # a frame no row holds (CAN FD)
                    if msg is not None:
                        self._receive([msg], t_s)
                else:
                    return
        recv_all = self._recv_all
        if recv_all is not None:
            msgs = recv_all()
        else:
            recv, msgs = self._bus.recv, []
            while (msg := recv(0.0)) is not None:
                msgs.append(msg)
        self._receive(msgs, t_s)

    # ------------------------------------------------------------------ physics

    def _step(self) -> None:
        """One physics step: drive faults due, the drives' firmware, the disturbance, ``mj_step``, the
        truth row, and the frames the drives queued (only what can apply is looked at)."""
        arm, faults, bank = self.arm, self.faults, self._bank
        t = arm.time_s
        if t >= faults.next_drive_fault_s:
            for node, code in faults.drive_faults_due(t):
                self._by_node[node].inject_fault(code, t)
        tau = self._tau_drive
        queued = fw.step_torques(t, self._qvel, bank.I, bank.F, bank.rows, tau)
        if t >= self._dist_start_s:
            mean, sigma, factor = self._dist_draw
            self._tau_dist[:] = factor * self._dist_rng.normal(mean, sigma, len(tau))
            tau = np.add(tau, self._tau_dist, out=self._tau_plant)
        arm.step(tau)  # before the disturbance starts the drives' torque is the plant's
        if self._recorder is not None:
            self._recorder.record(
                arm.time_s, self._qpos, self._qvel, self._tau_drive, self._tau_dist, self._states, time.monotonic_ns()
            )
        if self._raw_out:
            if queued:
                self._send_rows(t)
        elif queued or faults.touches_tx:  # delayed frames may fall due
            self._send(bank.take_out(), t)

    # ------------------------------------------------------------------ clocks

    @property
    def idle_without_frames(self) -> bool:
        """Whether ``handle_frames`` does nothing while no frame has arrived (no frame fault holds any back)."""
        return self._no_frame_faults

    def handle_frames(self) -> None:
        """Lock-step: handle every frame that has arrived, at the current simulated time."""
        self._drain(self.arm.time_s)

    def advance(self) -> None:
        """Lock-step: step physics by one host period (the drives' firmware runs every step)."""
        for _ in range(self._steps):
            self._step()

    def run_realtime(self, stop: threading.Event) -> None:
        """Own clock: physics one timestep per absolute deadline; every frame answered on arrival.

        One thread does both, as drive firmware does: until the next step's deadline it blocks on
        the bus and handles each batch of frames as it lands (a SYNC latches, samples and replies at
        once, with no hand-off to another thread), then steps physics at the deadline. A SYNC waits
        at most for one step in progress (a few microseconds), and on the row-port path not even
        that: a step due beside the host's next SYNC (expected a period after the last) runs just
        after the window in which the host sends it and reads its answer (``SYNC_QUIET_*``), since
        the arm shares the host's CPU at a higher priority; simulated time keeps its grid.

        The joints are held at ``q0_rad`` until the first SYNC, so the arm does not fall under
        gravity while the host is still connecting (a real arm sits on its brakes); the drives'
        firmware (heartbeats, status) runs all the while.

        If the process falls more than ``max_lag_s`` behind (descheduled, suspended), the deadline
        grid restarts from now instead of bursting to catch up (counted in ``overruns``): simulated
        time pauses with the process. Bursting would step the drives through the stall in a blink
        with the host's commands of that time all handled before it, so a drive watchdog would see
        the host silent for the whole stall and trip on the simulator's hiccup.

        On a bus with a row port (the kernel-socket bus's ``row_port``) and no frame or position
        fault, the wait, the receive, the sender's check, the firmware kernel and the answer are
        one compiled call until the deadline (``firmware.serve_rows``): no Python between a SYNC's
        arrival and its FEEDBACK. Python takes what it leaves: a sender not yet checked, a cut
        datagram, frames of another kind (as messages), rows the kernel stops at.
        """
        dt, max_lag = round(self.config.timestep_s * 1e9), round(self.config.lag_limit_s * 1e9)
        q0 = np.array(self.config.q0_rad, dtype=np.float64)
        zero = np.zeros_like(q0)
        now, cnt = time.monotonic_ns, self._bank.cnt
        row_port = getattr(self._bus, "row_port", None) if self._no_frame_faults else None  # else: one by one
        port = row_port() if row_port is not None else None
        self._raw_out = port is not None
        deadline = now()
        while not stop.is_set():
            deadline += dt
            # the step's wall time: the deadline, or just after the window around the host's SYNC
            due = deadline if port is None else self._clear_of_sync(deadline, int(port.io[fw.IO_SYNC_NS]))
            if port is not None:
                self._serve_port(port, due)
            else:
                self._receive_until(due)
            t = self.arm.time_s
            if self.faults.touches_rx:
                for delayed in self.faults.due("rx", t):
                    self._handle([delayed], t)
            self._step()
            if not cnt[fw.CNT_SYNCS]:  # brakes on until the host's first SYNC: no fall while it connects
                self.arm.set_state(q0, zero)
            if now() - due > max_lag:  # late against when it was due, a moved step included
                self.overruns += 1
                deadline = now()

    def _clear_of_sync(self, deadline_ns: int, last_sync_ns: int) -> int:
        """When to step for ``deadline_ns``: the deadline, or just after the quiet window around the
        host's next SYNC (expected a period after the last) when the deadline falls inside it. The
        simulated clock keeps its grid; only the wall time of a step moves, by at most the window."""
        period = self._period_ns
        if not last_sync_ns or deadline_ns - last_sync_ns > SYNC_EXPECTED_PERIODS * period:
            return deadline_ns  # no host SYNCing: nothing to keep clear of
        k = max(1, -(-(deadline_ns - SYNC_QUIET_AFTER_NS - last_sync_ns) // period))  # the first not yet past
        expected = last_sync_ns + k * period
        if expected - SYNC_QUIET_BEFORE_NS <= deadline_ns < expected + SYNC_QUIET_AFTER_NS:
            return expected + SYNC_QUIET_AFTER_NS
        return deadline_ns

    def _serve_port(self, port: RowPort, deadline_ns: int) -> None:
        """Until ``deadline_ns``: the compiled loop (``firmware.serve_rows``) receives each member's
        datagram, handles it and answers, in one call; Python takes only what it leaves (a sender
        to check, a kernel stop, frames of another kind, a signal, an error)."""
        bus, bank, q, qd = self._bus, self._bank, self._qpos, self._qvel
        rows, I, F, io, scratch = bank.rows, bank.I, bank.F, port.io, self._scratch
        serve, refresh, t = fw.serve_rows, bus.refresh_port, self.arm.time_s  # type: ignore[attr-defined]
        while True:
            refresh()
            status = serve(
                port.fd, deadline_ns, scratch, port.name, port.control, port.trusted, port.trusted_len,
                port.peers, port.peer_len, io, rows, t, q, qd, I, F,
            )  # fmt: skip
            if status == fw.SERVE_DEADLINE:
                return
            syncs = bank.cnt[fw.CNT_SYNCS]
            if status == fw.SERVE_KERNEL:
                self._kernel(int(io[fw.IO_ROWS]), t, None, int(io[fw.IO_AT]))
            elif status == fw.SERVE_ADMIT:
                n = bus.admit_port_datagram(bank.rows_view)  # type: ignore[attr-defined]
                if n:
                    self._kernel(n, t, None)
                elif bus.pending_frames:  # type: ignore[attr-defined]
                    self._drain_pending(t)
            elif status == fw.SERVE_ERROR:
                raise port_error(io)
            if bank.cnt[fw.CNT_SYNCS] != syncs:  # a SYNC Python handled: when the host sent it, as serve_rows notes
                io[fw.IO_SYNC_NS] = io[fw.IO_WOKE_NS]
            # SERVE_SIGNAL: the signal's Python handler ran on the way back here; look again

    def _drain_pending(self, t_s: float) -> None:
        """The frames a datagram left as messages (``pending_frames``: one datagram's, bounded) and
        nothing behind them, so ``serve_rows`` never answers a newer datagram before them."""
        recv, bus = self._bus.recv, self._bus
        msgs = [m for _ in range(bus.pending_frames) if (m := recv(0.0)) is not None]  # type: ignore[attr-defined]
        self._receive(msgs, t_s)

    def _receive_until(self, deadline_ns: int) -> None:
        """Until ``deadline_ns``: every frame handled as it arrives, as messages (the per-frame path:
        frame faults, or a bus without a row port)."""
        recv, now = self._bus.recv, time.monotonic_ns
        while (delay := deadline_ns - now()) > 0:
            msg = recv(delay * 1e-9)
            if msg is None:
                continue  # the deadline came (or an early wake-up: look again)
            msgs = [msg]  # and the rest of its datagram; bounded, so a flood cannot stop the physics
            while len(msgs) < DRAIN_FRAMES and (more := recv(0.0)) is not None:
                msgs.append(more)
            self._receive(msgs, self.arm.time_s)

    def close(self) -> None:
        """Save the ground truth if asked (idempotent); the bus stays the caller's."""
        if self._recorder is not None and self.config.record_path:
            recorder, self._recorder = self._recorder, None
            try:
                recorder.save(self.config.record_path)
            except OSError as exc:  # disk full: one line; the atomic save left no partial file
                print(f"virtual arm: ground truth not saved to {self.config.record_path}: {exc}", file=sys.stderr)
