"""One deployment from profile to summary: build, enable, run the loop, always end safe, summarise.

Lifecycle: configure (build objects) -> enable -> run -> stop | fault -> safe state -> summary.
SIGINT and SIGTERM stop the loop between cycles and stay caught until the log is finalised; whatever
happens, the drives are disabled (or ESTOPped after a fault and watched until safe), the recorder
finishes its file, and the status file says how the run ended.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from hilctl.analysis.summary import summarize
from hilctl.analysis.truth import with_truth
from hilctl.config.loader import LoadedProfile, profile_yaml
from hilctl.config.profile import Profile
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.daemon import registry
from hilctl.daemon.can_tap import RecordingBus
from hilctl.daemon.endings import hold_safe, ramp_down_and_disable
from hilctl.daemon.loop import run_loop
from hilctl.exceptions import CommLossError, DeploymentIdError, DriveFaultError, RecorderError
from hilctl.exit_codes import EXIT_ERROR, EXIT_FAULT, EXIT_OK, EXIT_UNSAFE
from hilctl.recorder.process import Recorder
from hilctl.recorder.reader import read_log
from hilctl.stop_signals import stop_on_signals
from hilctl.watchdogs import Watchdogs
from hilctl_drivers.base import ArmDriver, DriverState, JointInfo
from hilctl_drivers.link import ArmLink, LinkContext, Supervision, open_link
from hilctl_drivers.realtime import realtime_section
from hilctl_drivers.timer import CycleTimer
from hilctl_sim.urdf import profile_urdf

ESTOP_HOST_FAULT = 1
DISK_FULL_BYTES = 1 << 20  # a log folder with less free space than this is reported full
FEEDBACK_WAIT_FRACTION = 0.7  # of the period: the longest read() waits for a joint's feedback

Progress = Callable[[int, float, float, float], None]
PROGRESS_S = 0.25  # the status thread's wake-up: at most this often a progress line
STATUS_EVERY = 4  # of those wake-ups: the status file is rewritten about once a second


@dataclass(frozen=True)
class RunOptions:
    """What the CLI adds to a profile: the deployment id (``start`` chooses it)."""

    deployment_id: str | None = None


@dataclass
class RunOutcome:
    exit_code: int
    summary: dict[str, Any]


def joints_of(profile: Profile) -> tuple[JointInfo, ...]:
    return tuple(
        JointInfo(j.name, j.node_id, j.torque_limit_nm, j.position_min_rad, j.position_max_rad)
        for j in profile.arm.joints
    )


def torque_limit_value(joints: tuple[JointInfo, ...]) -> float | list[float]:
    """The log's ``torque_limit_nm``: one number when every joint shares it (the form older logs and
    scripts know), else one entry per joint, in joint order."""
    limits = [float(j.torque_limit_nm) for j in joints]
    return limits[0] if len(set(limits)) == 1 else limits


class _StatusPublisher:
    """Rewrites this deployment's status file about once a second, and shows the run's progress
    (at most every ``PROGRESS_S``), from a side thread: the loop only hands its numbers over
    (``update``). A console line costs the interpreter about 0.4 ms, and a terminal that stops
    reading would block its writer: neither may land in a control cycle."""

    def __init__(self, status: registry.DeploymentStatus, progress: Progress | None = None, duration_s: float = 0.0):
        self.status = status
        self.cycles = 0
        self._progress = progress
        self._duration_s = duration_s
        self._latest: tuple[int, float, float] | None = None  # cycles, t_s, worst |e| since the last line
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hilctl-status", daemon=True)

    def start(self) -> None:
        registry.write_status(self.status)
        self._thread.start()

    def update(self, cycles: int, t_s: float, worst_error_rad: float) -> None:
        """The loop's progress (every ``PROGRESS_EVERY`` cycles): two stores, nothing else."""
        self.cycles = cycles
        self._latest = (cycles, t_s, worst_error_rad)

    def _run(self) -> None:
        wakes = 0
        while not self._stop.wait(PROGRESS_S):
            latest, self._latest = self._latest, None
            if latest is not None and self._progress is not None:
                cycles, t_s, worst = latest
                self._progress(cycles, t_s, self._duration_s, worst)
            wakes += 1
            if wakes % STATUS_EVERY == 0:
                self.status.cycles = self.cycles
                registry.write_status(self.status)

    def finish(self, state: str, exit_code: int, reason: str) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.status.cycles, self.status.state = self.cycles, state
        self.status.exit_code, self.status.reason = exit_code, reason
        registry.write_status(self.status)


def _metadata(loaded: LoadedProfile, joints: tuple[JointInfo, ...]) -> dict[str, str]:
    """What ``analyze`` needs from a log alone (values are strings; lists and numbers as JSON)."""
    profile = loaded.profile
    dep = profile.deployment
    return {
        "profile_name": loaded.name,
        "profile_source": str(loaded.source_path),
        "overrides": json.dumps(list(loaded.overrides)),
        "rate_hz": repr(dep.rate_hz),
        "period_s": repr(dep.period_s),
        "torque_limit_nm": json.dumps(torque_limit_value(joints)),
        "clock": "lockstep" if profile.lockstep else "realtime",
        "link": profile.link.kind,
        "joints": json.dumps([j.name for j in joints]),
        "controller": profile.controller.kind,
        "duration_s": repr(dep.duration_s),
    }


def supervision_of(profile: Profile) -> Supervision:
    """What the daemon asks of the link's driver: the profile's joints and supervision thresholds."""
    d = profile.driver
    return Supervision(
        joints_of(profile),
        feedback_timeout_s=FEEDBACK_WAIT_FRACTION * profile.deployment.period_s,
        missing_limit=d.feedback_timeout_cycles,
        stale_limit=d.stale_feedback_cycles,
        seq_lag_limit=d.max_seq_lag,
        heartbeat_timeout_s=d.heartbeat_timeout_s,
    )


def _end_state(exit_code: int, reason: str) -> str:
    if exit_code == EXIT_OK:
        return "stopped" if reason == "stopped" else "finished"
    return "fault" if exit_code in (EXIT_FAULT, EXIT_UNSAFE) else "error"


def run_deployment(
    loaded: LoadedProfile, options: RunOptions = RunOptions(), progress: Progress | None = None
) -> RunOutcome:
    """Run the profile's deployment to its end (duration, stop signal or fault) and summarise it."""
    dep_id = options.deployment_id or registry.new_deployment_id(loaded.name)
    lock = registry.claim(dep_id)  # one run per id; also what proves this process is the run to ``stop``
    try:
        return _run_claimed(loaded, dep_id, progress)
    finally:
        registry.release(dep_id, lock)


def _run_claimed(loaded: LoadedProfile, dep_id: str, progress: Progress | None) -> RunOutcome:
    profile = loaded.profile
    out_dir = Path(profile.recorder.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    joints = joints_of(profile)
    recorder = Recorder(
        out_dir,
        dep_id,
        len(joints),
        metadata=_metadata(loaded, joints),
        profile_yaml=profile_yaml(profile),
        options=profile.recorder,
        urdf=profile_urdf(profile),
    )
    if recorder.log_path.exists():  # the writer creates it O_EXCL too: this is the clear message
        raise DeploymentIdError(f"{recorder.log_path} exists: a run with id {dep_id!r} wrote there; choose another id")
    publisher = _StatusPublisher(
        registry.DeploymentStatus(
            id=dep_id, profile=loaded.name, state="running", pid=os.getpid(), log=str(recorder.log_path)
        ),
        progress,
        profile.deployment.duration_s,
    )
    stop = threading.Event()
    exit_code, reason = EXIT_ERROR, "error: did not start"
    publisher.start()
    try:
        with stop_on_signals(stop):
            exit_code, reason = _run(loaded, dep_id, out_dir, recorder, publisher, stop)
            summary, failure = _finish_and_summarise(recorder)
            if failure is not None and exit_code == EXIT_OK:  # the log of a clean run is incomplete
                exit_code, reason = EXIT_FAULT, f"fault: {failure}"
    except BaseException as exc:
        exit_code, reason = EXIT_ERROR, f"error: {type(exc).__name__}: {exc}"
        raise
    finally:
        recorder.finish()
        publisher.finish(_end_state(exit_code, reason), exit_code, reason)
    summary.update(deployment_id=dep_id, profile=loaded.name, exit_reason=reason, exit_code=exit_code)
    return RunOutcome(exit_code, summary)


def _disk_full(folder: Path) -> str:
    """Why a writer dies most often: say so when its folder has (almost) no space left."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return ""
    return f"; disk full: {free} bytes free in {folder}" if free < DISK_FULL_BYTES else ""


def _finish_and_summarise(recorder: Recorder) -> tuple[dict[str, Any], str | None]:
    """Close the log and summarise what it holds; a writer that died (killed, disk full) left a file
    the reader recovers, so its failure is reported with the summary, not instead of it."""
    failure: str | None = None
    try:
        final = recorder.finish()
    except RecorderError as exc:
        failure = str(exc) + _disk_full(recorder.out_dir)
        final = recorder.finish()  # idempotent: what was written before the writer failed
    try:
        if not final.paths:
            raise RecorderError(f"no log file was written in {recorder.out_dir}")
        summary = summarize(with_truth(read_log(final.paths if len(final.paths) > 1 else final.paths[0])))
    except RecorderError as exc:
        failure = failure or str(exc)
        summary = {
            "log": str(recorder.log_path),
            "cycles": 0,
            "records_dropped": final.records_dropped,
            "recovered": False,
            "faults": [],
            "unreadable": str(exc),
        }
    if failure is not None:
        summary["recorder_failure"] = failure
    return summary, failure


def _run(
    loaded: LoadedProfile,
    dep_id: str,
    out_dir: Path,
    recorder: Recorder,
    publisher: _StatusPublisher,
    stop: threading.Event,
) -> tuple[int, str]:
    """Build, enable and run; every exit path leaves the drives disabled or ESTOPped and watched."""
    profile = loaded.profile
    dep = profile.deployment
    listen_cycles = round(dep.safe_listen_s / dep.period_s)
    driver: ArmDriver | None = None
    link: ArmLink | None = None
    timer: CycleTimer | None = None
    with ExitStack() as stack:
        try:
            # the writer's interpreter starts (about as long as the controller's cache load) while
            # the link and the controller are built; their events queue until it is ready
            recorder.spawn()
            link = open_link(profile, LinkContext(dep_id, out_dir))
            stack.callback(link.close)
            if link.simulated:
                recorder.clock.follow(link.clock_ns)  # the log's time axis is simulated time
            for key, value in link.info().items():
                recorder.event("info", message=f"link {key}: {value}", **{key: value})

            def tap(bus: can.BusABC) -> can.BusABC:
                recording = RecordingBus(bus, recorder)
                stack.callback(recording.shutdown)
                return recording

            driver = link.driver(supervision_of(profile), tap if recorder.can_enabled else None)
            stack.callback(_record_counters, recorder, driver)  # after close: its disable is counted
            stack.callback(driver.close)
            t0 = time.perf_counter()
            controller = build_controller(
                profile.controller,
                TwoLinkModel(profile.arm.model.params()),
                profile.trajectory.sinusoid(),
                dep.period_s,
                profile.filter,
            )
            # a compiled core compiles (or loads its cache) here, never inside the loop
            recorder.event(
                "info",
                message=f"controller {controller.label} ready",
                core=profile.controller.core,
                build_s=time.perf_counter() - t0,
            )
            watchdogs = Watchdogs.from_profile(profile)
            timer = link.timer(dep.period_s)
            recorder.wait_ready()  # a writer that died or hangs ends the run here, before the drives move
            driver.open()

            # a simulated arm never sleeps: realtime priority or locked memory would only starve the host
            with realtime_section(profile.realtime, enabled=not link.simulated) as warnings:
                for w in warnings:
                    recorder.event("info", message=w)
                # enable last: from here on the drive watchdogs expect a command every cycle
                driver.enable()
                recorder.event("state", state="enabled", deployment=dep_id, profile=loaded.name)
                result = run_loop(
                    driver,
                    controller,
                    watchdogs,
                    recorder,
                    timer,
                    round(dep.duration_s * dep.rate_hz),
                    stop,
                    truth=link.truth,
                    progress=publisher.update,
                )
                # at once, still on the loop's cadence: the drive watchdogs expect a command every cycle
                if result.fault and not recorder.alive():  # saved by ``Recorder.finish``'s rescue
                    recorder.event("fault", cause=result.reason.removeprefix("fault: "), check="recorder")
                if result.fault:
                    code = hold_safe(driver, recorder, timer, listen_cycles, ESTOP_HOST_FAULT, link.true_states)
                else:
                    recorder.event("state", state=result.reason)
                    code = ramp_down_and_disable(driver, recorder, timer, dep.period_s)
            publisher.cycles = result.cycles
            if code != EXIT_OK and not result.fault:
                return code, f"fault: {result.reason}, but the drives did not disable on command"
            return code, result.reason
        except (CommLossError, DriveFaultError) as exc:
            recorder.event(
                "fault", cause=str(exc), check="link_loss" if isinstance(exc, CommLossError) else "drive_fault"
            )
            code = EXIT_FAULT
            if driver is not None and driver.state is not DriverState.CLOSED and link is not None:
                code = hold_safe(
                    driver,
                    recorder,
                    timer or link.timer(dep.period_s),
                    listen_cycles,
                    ESTOP_HOST_FAULT,
                    link.true_states,
                )
            return code, f"fault: {exc}"
        except BaseException as exc:
            recorder.event("fault", cause=f"{type(exc).__name__}: {exc}")
            if driver is not None:
                with suppress(Exception):
                    driver.estop(ESTOP_HOST_FAULT)
            raise


def _record_counters(recorder: Recorder, driver: ArmDriver) -> None:
    """The driver's counters and last drive STATUS: a final event, and the log's result metadata."""
    recorder.event("driver", **driver.counters())
