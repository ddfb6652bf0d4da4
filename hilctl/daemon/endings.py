"""How a run ends with the arm safe, and what the log says about it.

- A clean end (the duration ran out, ``hilctl stop``, Ctrl-C) ramps the last command down to zero
  over ``RAMP_S`` on the loop's own cadence, then disables every drive explicitly: the drives never
  wait for their watchdog (which would put them in safe-hold and raise EMCY 0x8130). A drive that
  does not disable (and is not safe on its own) is ESTOPped, as after a fault.
- A fault ESTOPs the drives and listens for the profile's ``deployment.safe_listen_s`` on the
  link's timer, so the log shows the drives reach safe-hold / torque-off. What was observed decides
  the exit status: safe drives give ``EXIT_FAULT``; a drive still reported enabled, or not heard at
  all since the ESTOP ("unknown": its last state is stale), gives ``EXIT_UNSAFE``; so does a drive
  seen safe and then ENABLED again (someone else re-enabled it): the final event names it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hilctl.exit_codes import EXIT_FAULT, EXIT_OK, EXIT_UNSAFE
from hilctl.recorder.process import Recorder
from hilctl_drivers.base import ArmDriver, DriveState, JointSample
from hilctl_drivers.timer import CycleTimer

#: a clean end takes the torque from its last value to zero over this long
RAMP_S = 0.05
#: cycles a clean end waits for every drive to report DISABLED
DISABLE_CHECKS = 5
#: the ESTOP reason of a clean end whose disable did not take
ESTOP_DISABLE_FAILED = 2
SAFE_STATES = frozenset({DriveState.SAFE_HOLD, DriveState.TORQUE_OFF, DriveState.FAULT, DriveState.DISABLED})


def ramp_down_and_disable(driver: ArmDriver, recorder: Recorder, timer: CycleTimer, period_s: float) -> int:
    """Ramp the held torque to zero, disable the drives and log what they report.

    Returns ``EXIT_OK`` when every drive reports DISABLED; ``EXIT_FAULT`` (a logged fault) when a
    drive is safe but got there on its own (its watchdog fired: the host stalled); ``EXIT_UNSAFE``
    when a drive still reports ENABLED.
    """
    start = list(driver.last_command_nm)
    steps = max(1, round(RAMP_S / period_s))
    for k in range(steps - 1, -1, -1):
        driver.read()
        driver.write([v * k / steps for v in start])
        timer.wait()
    driver.disable()
    states: tuple[DriveState, ...] = ()
    for _ in range(DISABLE_CHECKS):  # late answers (a loaded host) count: they are newer than any before
        states = driver.read().states
        timer.wait()
        if all(s is DriveState.DISABLED for s in states):
            break
    names = [s.name.lower() for s in states]
    if states and all(s is DriveState.DISABLED for s in states):
        recorder.event("state", state="disabled", drive_states=names, ramp_s=steps * period_s)
        return EXIT_OK
    safe = bool(states) and all(s in SAFE_STATES for s in states)
    recorder.event(
        "fault",
        cause="the drives did not disable on the host's command at the end"
        + (" (they reached their safe state on their own: the host stalled)" if safe else ": ESTOP"),
        check="drive_fault",
        drive_states=names,
    )
    if not safe:  # no end leaves a drive enabled: what does not disable is ESTOPped (and latched)
        return hold_safe(driver, recorder, timer, 2 * DISABLE_CHECKS, ESTOP_DISABLE_FAILED)
    recorder.event("state", state="safe", drive_states=names)
    return EXIT_FAULT


def hold_safe(
    driver: ArmDriver,
    recorder: Recorder,
    timer: CycleTimer,
    listen_cycles: int,
    reason: int,
    true_states: Callable[[], tuple[DriveState, ...] | None] = lambda: None,
) -> int:
    """ESTOP, then listen ``listen_cycles`` periods of the link's timer (a lock-step timer moves the
    simulated arm meanwhile); return the exit status the observed drive states call for."""
    driver.estop(reason)
    sample: JointSample | None = None
    # answered since the ESTOP: the drives latch no command any more, so their answers stay "late"
    # against the last one sent; any answer after the ESTOP reports the drive's state since
    heard = [False] * len(driver.joints)
    was_safe = [False] * len(driver.joints)
    reenabled = [False] * len(driver.joints)
    for _ in range(listen_cycles):
        sample = driver.read()
        answered = sample.fresh if sample.heard is None else sample.heard
        for i, (s, a) in enumerate(zip(sample.states, answered)):
            if a:
                heard[i] = True
                reenabled[i] = reenabled[i] or (was_safe[i] and s is DriveState.ENABLED)
                was_safe[i] = was_safe[i] or s in SAFE_STATES
        timer.wait()
    last = sample.states if sample is not None else ()
    seen = [s.name.lower() if h else "unknown" for s, h in zip(last, heard)]
    safe = bool(last) and not any(reenabled) and all(h and s in SAFE_STATES for s, h in zip(last, heard))
    fields: dict[str, Any] = {"drive_states": seen, "listened_s": listen_cycles * timer.period_s}
    states = true_states()
    if states is not None:
        fields["true_drive_states"] = [s.name.lower() for s in states]
    if any(reenabled):
        fields["reenabled_drives"] = [j.name for j, r in zip(driver.joints, reenabled) if r]
    state = "re-enabled after the safe state" if any(reenabled) else "safe" if safe else "not seen safe"
    recorder.event("state", state=state, **fields)
    return EXIT_FAULT if safe else EXIT_UNSAFE
