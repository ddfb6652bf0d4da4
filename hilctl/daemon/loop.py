"""The control loop: read, compute, check, write, record, wait; one record per cycle.

The controller's states are integrated (``Controller.advance``) over the grid time that really
passed, with the torque the drives held, so a skipped deadline cannot desynchronise them. That
integration runs inside the next ``read()``, once its SYNC is out: the bus round trip is the
loop's idle time, and compute after the feedback is then only the torque law.

The hot path allocates nothing of note: the cycle record is one reusable numpy buffer whose field
views are bound once, and the recorder takes it without blocking (a full ring drops and counts).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilctl.checks import Check
from hilctl.control.base import Controller
from hilctl.drivers.base import ArmDriver, DriveState, JointSample
from hilctl.recorder.process import Recorder
from hilctl.watchdogs import Verdict, Watchdogs
from hilctl.daemon.timer import CycleTimer

Truth = Callable[[], tuple[np.ndarray, np.ndarray]]
Progress = Callable[[int, float, float], None]
PROGRESS_EVERY = 100  # cycles between progress callbacks (status file, console line)


class PendingAdvance:
    """The controller's integration of the last sample, for ``ArmDriver.read(while_waiting=...)``."""

    def __init__(self, controller: Controller) -> None:
        self._controller = controller
        self._tau: np.ndarray | None = None
        self._dt = 0.0

    def set(self, tau_nm: np.ndarray, dt_s: float) -> None:
        self._tau, self._dt = tau_nm, dt_s

    def __call__(self) -> None:
        if self._tau is not None:
            tau, self._tau = self._tau, None
            self._controller.advance(tau, self._dt)


@dataclass
class LoopResult:
    """How the loop ended: ``reason`` is "completed", "stopped", the first trip's cause or the
    recorder's death (the loop stops rather than drive an arm unrecorded)."""

    cycles: int
    reason: str
    fault: bool


class CycleRecord:
    """The reusable record buffer with every field view bound once (no lookups per cycle)."""

    def __init__(self, recorder: Recorder) -> None:
        self.buf = recorder.record_buffer()
        self.view = {name: self.buf[name] for name in self.buf.dtype.names or ()}
        self.view["q_true"][...] = math.nan
        self.view["qdot_true"][...] = math.nan


def run_loop(
    driver: ArmDriver,
    controller: Controller,
    watchdogs: Watchdogs,
    recorder: Recorder,
    timer: CycleTimer,
    n_cycles: int,
    stop: threading.Event,
    *,
    truth: Truth | None = None,
    progress: Progress | None = None,
) -> LoopResult:
    """Run up to ``n_cycles``; return at once on a trip, leaving the safe state to the caller."""
    rec = CycleRecord(recorder)
    v = rec.view
    clock = recorder.clock
    state_of = np.array
    cycle = 0
    timer.start()
    first = True
    pending = PendingAdvance(controller)
    reason, fault = "completed", False
    while cycle < n_cycles:
        if stop.is_set():
            reason = "stopped"
            break
        sample: JointSample = driver.read(pending)
        read_ns = time.perf_counter_ns()
        t_ns = timer.t_ns
        t = t_ns * 1e-9
        q = sample.q_rad
        if first:
            controller.reset(t, q)
            first = False
        tau_cmd = controller.compute(t, q)
        tel = controller.telemetry()
        verdict = watchdogs.check(
            q=q, tau_cmd=tau_cmd, qdot_est=tel.xhat[:, 1], error=tel.e, sample=sample,
            overruns_in_a_row=timer.overruns_in_a_row,
        )
        driver.write(verdict.tau_nm)
        compute_s = (time.perf_counter_ns() - read_ns) * 1e-9

        buf = rec.buf
        buf["t_ns"] = clock.now_ns()
        buf["cycle"] = cycle
        buf["t_s"] = t
        v["q"][...] = q
        v["q_filt"][...] = tel.q_filt
        v["xhat"][...] = tel.xhat.ravel()
        v["q_d"][...] = tel.q_d
        v["qdot_d"][...] = tel.qdot_d
        v["e"][...] = tel.e
        v["r"][...] = tel.r
        v["chi"][...] = tel.chi
        v["tau_cmd"][...] = tau_cmd
        v["tau_applied"][...] = verdict.tau_nm
        v["tau_meas"][...] = sample.tau_nm
        if truth is not None:
            q_true, qdot_true = truth()
            v["q_true"][...] = q_true
            v["qdot_true"][...] = qdot_true
        buf["nn_norm"] = tel.nn_norm
        buf["lateness_s"] = timer.lateness_s
        buf["compute_s"] = compute_s
        buf["overrun"] = 1 if timer.overruns_in_a_row else 0
        buf["watchdog_flags"] = int(verdict.flags)
        v["drive_state"][...] = state_of(sample.states, dtype=np.uint8)
        recorder.record(buf)
        if verdict.flags:
            _report(recorder, watchdogs, verdict, t, cycle)
        cycle += 1
        if cycle % PROGRESS_EVERY == 0:
            if not recorder.alive():  # never run an arm unrecorded
                reason, fault = "fault: recorder writer died", True
                break
            if progress is not None:
                progress(cycle, t, float(np.max(np.abs(tel.e))))
        if verdict.tripped:
            reason, fault = f"fault: {verdict.cause}", True
            break
        timer.wait()
        # over the grid time that really passed (more than one period when the timer skipped
        # deadlines after an overrun: the drives held this torque all along); integer ns, so every
        # period gives the same dt and the controller's step constants are not recomputed
        pending.set(verdict.tau_nm, (timer.t_ns - t_ns) * 1e-9)
    return LoopResult(cycle, reason, fault)


def _report(recorder: Recorder, watchdogs: Watchdogs, verdict: Verdict, t: float, cycle: int) -> None:
    """One event per check the first time it fires, and one for the trip."""
    for check in Check:
        if check in verdict.flags and watchdogs.first_time(check):
            recorder.event("watchdog", cycle=cycle, check=check.key, t_s=t,
                           policy=watchdogs.policy(check), message=verdict.messages.get(check, ""))
    if verdict.trip is not None:
        recorder.event("fault", cycle=cycle, t_s=t, cause=verdict.cause,
                       **{k: v for k, v in verdict.trip.to_dict().items() if k != "cycle"})


def hold_safe(driver: ArmDriver, recorder: Recorder, listen_cycles: int, period_s: float, lockstep: bool,
              reason: int, true_states: Callable[[], tuple[DriveState, ...]] | None = None) -> None:
    """ESTOP, then keep listening for ``listen_cycles`` periods so the log shows the safe state reached.

    A joint whose feedback stopped is reported "unknown" (its last state is stale); an in-process
    virtual arm also reports what its drives really are.
    """
    driver.estop(reason)
    sample: JointSample | None = None
    for _ in range(listen_cycles):
        sample = driver.read()
        if not lockstep:
            time.sleep(period_s)
    seen = [] if sample is None else [s.name.lower() if fresh else "unknown"
                                      for s, fresh in zip(sample.states, sample.fresh)]
    fields: dict[str, Any] = {"drive_states": seen}
    if true_states is not None:
        fields["true_drive_states"] = [s.name.lower() for s in true_states()]
    recorder.event("state", state="safe", **fields)
