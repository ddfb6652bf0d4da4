"""One deployment from profile to summary: build, enable, run the loop, always end safe, summarise.

Lifecycle: configure (build objects) -> enable -> run -> stop | fault -> safe state -> summary.
SIGINT and SIGTERM stop the loop between cycles; whatever happens, the drives are disabled (or
ESTOPped after a trip), the recorder finishes its file, and the summary is read back from that file.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import hilctl
from hilctl.analysis.summary import summarize
from hilctl.config.loader import LoadedProfile, profile_yaml
from hilctl.config.profile import Profile
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.daemon import registry
from hilctl.daemon.arm_link import open_arm_link
from hilctl.daemon.loop import hold_safe, run_loop
from hilctl.daemon.realtime import realtime_section
from hilctl.daemon.timer import make_timer
from hilctl.drivers.base import JointInfo
from hilctl.drivers.can_driver import CanArmDriver
from hilctl.exceptions import CommLossError, DriveFaultError
from hilctl.recorder.process import Recorder
from hilctl.recorder.reader import read_log
from hilctl.watchdogs import Watchdogs

EXIT_OK, EXIT_FAULT, EXIT_ERROR = 0, 3, 4
ESTOP_HOST_FAULT = 1
FEEDBACK_WAIT_FRACTION = 0.7  # of the period: the longest read() waits for a joint's feedback
SAFE_HOLD_S = 0.6  # listen this long after ESTOP: the drives reach safe-hold, then torque-off (0.5 s)

Progress = Callable[[int, float, float, float], None]


@dataclass(frozen=True)
class RunOptions:
    """What the CLI adds to a profile: the deployment id (``start`` chooses it)."""

    deployment_id: str | None = None


@dataclass
class RunOutcome:
    exit_code: int
    summary: dict[str, Any]


def joints_of(profile: Profile) -> tuple[JointInfo, ...]:
    return tuple(JointInfo(j.name, j.node_id, j.torque_limit_nm, j.position_min_rad, j.position_max_rad)
                 for j in profile.arm.joints)


@contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGINT/SIGTERM set ``stop``; the loop ends between cycles and cleans up normally."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in previous:
        signal.signal(s, lambda *_: stop.set())
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


class _StatusPublisher:
    """Rewrites this deployment's status file about once a second from a side thread."""

    def __init__(self, status: registry.DeploymentStatus) -> None:
        self.status = status
        self.cycles = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hilctl-status", daemon=True)

    def start(self) -> None:
        registry.write_status(self.status)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(1.0):
            self.status.cycles = self.cycles
            registry.write_status(self.status)

    def finish(self, state: str, exit_code: int, reason: str) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.status.cycles, self.status.state = self.cycles, state
        self.status.exit_code, self.status.reason = exit_code, reason
        registry.write_status(self.status)


def run_deployment(loaded: LoadedProfile, options: RunOptions = RunOptions(),
                   progress: Progress | None = None) -> RunOutcome:
    """Run the profile's deployment to its end (duration, stop signal or fault) and summarise it."""
    profile = loaded.profile
    dep = profile.deployment
    dep_id = options.deployment_id or registry.new_deployment_id(loaded.name)
    out_dir = Path(profile.recorder.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lockstep = dep.clock == "lockstep"
    n_cycles = round(dep.duration_s * dep.rate_hz)
    joints = joints_of(profile)
    limit = min(j.torque_limit_nm for j in joints)
    metadata = {
        "profile_name": loaded.name, "profile_source": str(loaded.source_path),
        "overrides": json.dumps(list(loaded.overrides)), "rate_hz": repr(dep.rate_hz),
        "period_s": repr(dep.period_s), "torque_limit_nm": repr(limit), "clock": dep.clock,
        "joints": json.dumps([j.name for j in joints]), "controller": profile.controller.kind,
        "duration_s": repr(dep.duration_s),
    }
    recorder = Recorder(out_dir, dep_id, len(joints), metadata=metadata,
                        profile_yaml=profile_yaml(profile), options=profile.recorder)
    publisher = _StatusPublisher(registry.DeploymentStatus(
        id=dep_id, profile=loaded.name, state="running", pid=_pid(), log=str(recorder.log_path)))
    stop = threading.Event()
    exit_code, reason = EXIT_OK, "completed"
    publisher.start()
    with ExitStack() as stack, _stop_on_signals(stop):
        stack.callback(recorder.finish)
        try:
            recorder.start()
            link = open_arm_link(profile, stack, dep_id, out_dir)
            driver = CanArmDriver(link.bus, joints, after_sync=link.after_sync,
                                  feedback_timeout_s=FEEDBACK_WAIT_FRACTION * dep.period_s,
                                  missing_limit=profile.driver.feedback_timeout_cycles,
                                  seq_lag_limit=profile.driver.max_seq_lag,
                                  heartbeat_timeout_s=profile.driver.heartbeat_timeout_s)
            stack.callback(driver.close)
            model = TwoLinkModel(profile.arm.model.params())
            controller = build_controller(profile.controller, model, profile.trajectory.sinusoid(),
                                          dep.period_s, profile.filter)
            watchdogs = Watchdogs.from_profile(profile)
            timer = make_timer(dep.clock, dep.period_s)
            driver.open()

            def on_cycle(cycles: int, t_s: float, worst_error_rad: float) -> None:
                publisher.cycles = cycles
                if progress is not None:
                    progress(cycles, t_s, dep.duration_s, worst_error_rad)

            with realtime_section(profile.realtime) as warnings:
                for w in warnings:
                    recorder.event("info", message=w)
                # enable last: from here on the drive watchdogs expect a command every cycle
                driver.enable()
                recorder.event("state", state="enabled", deployment=dep_id, profile=loaded.name)
                result = run_loop(driver, controller, watchdogs, recorder, timer, n_cycles, stop,
                                  truth=link.truth, progress=on_cycle)
            publisher.cycles = result.cycles
            reason = result.reason
            if result.fault:
                exit_code = EXIT_FAULT
                hold_safe(driver, recorder, round(SAFE_HOLD_S / dep.period_s), dep.period_s, lockstep,
                          ESTOP_HOST_FAULT, link.true_states)
            else:
                recorder.event("state", state=result.reason)
        except (CommLossError, DriveFaultError) as exc:
            exit_code, reason = EXIT_FAULT, f"fault: {exc}"
            recorder.event("fault", cause=str(exc))
            _estop_quietly(locals().get("driver"))
        except BaseException as exc:
            exit_code, reason = EXIT_ERROR, f"error: {type(exc).__name__}: {exc}"
            recorder.event("fault", cause=reason)
            _estop_quietly(locals().get("driver"))
            publisher.finish("error", exit_code, reason)
            raise
    final = recorder.finish()
    summary = summarize(read_log(final.paths if len(final.paths) > 1 else final.paths[0]))
    summary.update(deployment_id=dep_id, profile=loaded.name, exit_reason=reason, exit_code=exit_code)
    publisher.finish("stopped" if reason == "stopped" else ("fault" if exit_code else "finished"),
                     exit_code, reason)
    return RunOutcome(exit_code, summary)


def _estop_quietly(driver: CanArmDriver | None) -> None:
    if driver is not None:
        try:
            driver.estop(ESTOP_HOST_FAULT)
        except Exception:  # noqa: BLE001 - the bus may be what failed; close() still disables
            pass


def _pid() -> int:
    import os

    return os.getpid()
