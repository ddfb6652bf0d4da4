"""The control loop, one cycle as it happens: sync, advance, collect, compute, write, record, wait.

- **sync**: SYNC goes out; the drives latch the last command and sample.
- **advance**: while their answers are in flight, the controller integrates its states over the grid
  time that really passed (more than one period after skipped deadlines) with the torque the drives
  held: the bus round trip is the loop's idle time, and compute after the feedback is only the law.
- **collect**: this SYNC's feedback (and every link event since the last one).
- **compute**: the torque law, then the host watchdogs (check, clamp, trip). The controller is bound
  to the record buffer once: its compute writes the telemetry fields there itself and, compiled,
  tests the watchdogs' quiet region in the same kernel call; a cycle it proves quiet only runs the
  arm checks (``Watchdogs.check_quiet``), any other the full ``check``.
- **write**: the command, clamped once more on the wire's grid by the driver.
- **record**: the rest of one fixed-size record (a reusable buffer, field views bound once) to the recorder,
  which never blocks (a full ring drops and counts); link events and watchdog episodes to the log.
- **wait**: the link's timer (a lock-step timer advances the simulated arm here).

The run ends when the timer's grid reaches its duration, not after a count of cycles run: a
realtime run that skipped deadlines ends at its duration in wall time all the same.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hilctl.control.base import RECORD_FIELDS, Controller, RecordSlots
from hilctl.daemon.events import LoopEvents
from hilctl.recorder.process import Recorder
from hilctl.recorder.record import field_packer
from hilctl.watchdogs import Watchdogs
from hilctl_drivers.base import ArmDriver, JointSample
from hilctl_drivers.link import Truth
from hilctl_drivers.timer import ADVANCE, COLLECT, COMPUTE, RECORD, SYNC, WRITE, CycleTimer

Progress = Callable[[int, float, float], None]
PROGRESS_EVERY = 100  # cycles between progress callbacks (status file, console line)


@dataclass
class LoopResult:
    """How the loop ended: ``reason`` is "completed", "stopped", the first trip's cause or the
    recorder's death (the loop stops rather than drive an arm unrecorded)."""

    cycles: int
    reason: str
    fault: bool


class CycleRecord:
    """The reusable record buffer: array field views bound once, the scalar runs packed in one call
    each (``head``: t_ns .. t_s; ``tail``: lateness_s .. record_s), and the controller's fields as
    float64 words (``slots``)."""

    def __init__(self, buf: np.ndarray) -> None:
        self.buf = buf  # ``Recorder.record_buffer()``
        self.view = {name: self.buf[name] for name in self.buf.dtype.names or ()}
        self.view["q_true"][...] = math.nan
        self.view["qdot_true"][...] = math.nan
        self.raw = self.buf.data  # the record's memory, for pack_into
        self.head_at, self.head = field_packer(self.buf.dtype, "t_ns", "t_s")
        self.tail_at, self.tail = field_packer(self.buf.dtype, "lateness_s", "record_s")
        self.words = np.frombuffer(self.raw, np.float64)  # the same memory, as float64 words
        fields = self.buf.dtype.fields
        assert fields is not None
        offsets = [fields[name][1] for name in RECORD_FIELDS]
        if any(o % 8 or fields[name][0].base != np.float64 for o, name in zip(offsets, RECORD_FIELDS)):
            raise ValueError(f"the record's controller fields {RECORD_FIELDS} must be float64 on 8-byte offsets")
        self.at = np.array([o // 8 for o in offsets], np.int64)

    def slots(self, watchdogs: Watchdogs) -> RecordSlots:
        """Where a bound controller writes, with the watchdogs' quiet region to test."""
        bounds, prev = watchdogs.quiet_region()
        return RecordSlots(self.words, self.at, bounds, prev)


def run_loop(
    driver: ArmDriver,
    controller: Controller,
    watchdogs: Watchdogs,
    recorder: Recorder,
    timer: CycleTimer,
    n_cycles: int,
    stop: threading.Event,
    *,
    truth: Callable[[], Truth | None] = lambda: None,
    progress: Progress | None = None,
) -> LoopResult:
    """Run until the timer's grid reaches ``n_cycles`` periods (the run's duration by deadlines: skipped
    deadlines count, so a run that fell behind still ends on time); return at once on a trip,
    leaving the safe state to the caller."""
    rec = CycleRecord(recorder.record_buffer())
    buf, v, raw = rec.buf, rec.view, rec.raw
    head, head_at, tail, tail_at = rec.head.pack_into, rec.head_at, rec.tail.pack_into, rec.tail_at
    e_v, tau_applied_v, tau_meas_v = v["e"], v["tau_applied"], v["tau_meas"]
    q_true_v, qdot_true_v = v["q_true"], v["qdot_true"]
    law = controller.bind_record(rec.slots(watchdogs))  # compute + the record's controller fields
    check, check_quiet = watchdogs.check, watchdogs.check_quiet
    clock = recorder.clock
    events = LoopEvents(recorder, watchdogs)
    episodes = events.episodes
    sections = timer.section_s
    # the methods a cycle calls, looked up once
    begin, section, wait, stopped = timer.begin, timer.section, timer.wait, stop.is_set
    sync, collect, write = driver.sync, driver.collect, driver.write
    advance, record = controller.advance, recorder.record
    cycle = 0
    held: np.ndarray | None = None  # the torque the drives held since the last sample
    dt_s = 0.0
    reason, fault = "completed", False
    timer.start()
    while timer.cycle < n_cycles:
        if stopped():
            reason = "stopped"
            break
        begin()
        sync()
        section(SYNC)
        if held is not None:
            advance(held, dt_s)
        section(ADVANCE)
        sample: JointSample = collect()
        section(COLLECT)
        t_ns = timer.t_ns
        t = t_ns * 1e-9
        q = sample.q_rad
        if held is None:
            controller.reset(t, q)
        tau_cmd, quiet = law(t, q)
        if quiet:
            verdict = check_quiet(tau_cmd, sample=sample, overruns_in_a_row=timer.overruns_in_a_row)
        else:
            tel = controller.telemetry()
            verdict = check(
                q=q,
                tau_cmd=tau_cmd,
                qdot_est=tel.qdot_est,
                error=tel.e,
                sample=sample,
                overruns_in_a_row=timer.overruns_in_a_row,
            )
        section(COMPUTE)
        tau = verdict.tau_nm
        write(tau)
        section(WRITE)

        wall_ns = clock.wall_ns()
        head(raw, head_at, clock.from_source_ns(sample.t_ns), cycle, t)
        tau_applied_v[...] = tau
        tau_meas_v[...] = sample.tau_nm
        known = truth()
        if known is not None:
            q_true_v[...] = known.q_rad
            qdot_true_v[...] = known.qdot_rad_s
        section(RECORD)
        tail(
            raw,
            tail_at,
            timer.lateness_s,
            sections[COMPUTE],
            1 if timer.overruns_in_a_row else 0,
            verdict.flags,
            *sample.states,
            wall_ns,
            sections[SYNC],
            sections[ADVANCE],
            sections[COLLECT],
            sections[WRITE],
            sections[RECORD],
        )
        record(buf)
        if sample.events:
            events.link(sample.events, cycle, t)
        if verdict.flags or episodes:
            events.watchdog(verdict, cycle, t)
        cycle += 1
        if cycle % PROGRESS_EVERY == 0:
            if not recorder.alive():  # never run an arm unrecorded
                reason, fault = "fault: recorder writer died", True
                break
            if progress is not None:
                progress(cycle, t, float(np.max(np.abs(e_v))))
        if verdict.trip is not None:
            reason, fault = f"fault: {verdict.cause}", True
            break
        wait()
        # integer ns: every period gives the same dt, so the controller's step constants are reused
        held, dt_s = tau, (timer.t_ns - t_ns) * 1e-9
    return LoopResult(cycle, reason, fault)
