"""The link family: ``foreign_commander``, ``link_loss`` and ``drive_fault``, judged from the
supervision events of the driver's sample and the drives' states.

A lost node stays lost until its ``CommRestored`` and a faulted one until its ``FaultCleared``, so
those two checks fire every cycle in between. Inside the loop every drive must be ENABLED: a drive
that dropped to DISABLED (reboot, local stop) is a fault too, or the next command's enable flag
would re-arm it (the protocol forbids auto-resume).
"""

from __future__ import annotations

from hilctl.checks import ArmCheck, ArmFacts, Check, CheckKind, CheckOptions, Fire, FlagPolicy, register
from hilctl_drivers.base import DriveState, JointSample
from hilctl_drivers.supervision import (
    CommandMismatch,
    CommLoss,
    CommRestored,
    DriveFault,
    FaultCleared,
    Foreign,
    ForeignCommand,
    ForeignFrame,
    HeartbeatLost,
    ResetRefused,
    SeqGap,
)

BAD_STATES = frozenset({DriveState.DISABLED, DriveState.FAULT, DriveState.SAFE_HOLD, DriveState.TORQUE_OFF})


class ForeignCommanderCheck(CheckOptions):
    """A COMMAND, SYNC, ESTOP or enable the host did not send: a second commander on the bus."""

    # what a foreign frame, a never-sent seq echo or an unasked re-enable does
    policy: FlagPolicy = "trip"


class LinkLossCheck(CheckOptions):
    """Comm loss, sequence gap or silent heartbeat reported by the driver's link supervision."""

    # what a link event does
    policy: FlagPolicy = "trip"


class DriveFaultCheck(CheckOptions):
    """A drive reported a fault (EMCY) or left the enabled state."""

    # what a drive fault does
    policy: FlagPolicy = "trip"


class _ForeignCommander(ArmCheck):
    def __init__(self, arm: ArmFacts, fire: Fire) -> None:
        self._arm, self._fire = arm, fire

    def __call__(self, sample: JointSample | None, overruns_in_a_row: int) -> bool:
        if sample is None:
            return False
        ev = next((ev for ev in sample.events if isinstance(ev, Foreign)), None)
        if ev is not None:
            node, detail = foreign_detail(ev)
            self._fire(self._arm.joint_of(node) if node is not None else None, 0 if node is None else node, 0, detail)
        return False


class _LinkLoss(ArmCheck):
    def __init__(self, arm: ArmFacts, fire: Fire) -> None:
        self._arm, self._fire = arm, fire
        self.reset()

    def reset(self) -> None:
        self._lost: set[int] = set()

    def __call__(self, sample: JointSample | None, overruns_in_a_row: int) -> bool:
        if sample is None:  # judged on the driver's sample only
            return bool(self._lost)
        now: str | None = None
        node = 0  # the node the message names, so the joint reported is that one
        for ev in sample.events:
            if isinstance(ev, CommLoss):
                node = ev.node
                self._lost.add(ev.node)
                now = (
                    f"node {ev.node} data {ev.missed_cycles} commands old"
                    if ev.late
                    else f"node {ev.node} silent for {ev.missed_cycles} SYNCs"
                )
            elif isinstance(ev, CommRestored):
                self._lost.discard(ev.node)
            elif isinstance(ev, SeqGap):
                node = ev.node
                now = f"node {ev.node} seq echo lags by {ev.lag}"
            elif isinstance(ev, HeartbeatLost):
                node = ev.node
                now = f"node {ev.node} heartbeat silent for {ev.silent_s:.3g} s"
        if self._lost or now:
            node = node if now else min(self._lost)
            self._fire(self._arm.joint_of(node), len(self._lost), 0, now or f"node {node} feedback lost")
        return bool(self._lost)


class _DriveFault(ArmCheck):
    def __init__(self, arm: ArmFacts, fire: Fire) -> None:
        self._arm, self._fire = arm, fire
        self.reset()

    def reset(self) -> None:
        self._faulted: set[int] = set()

    def __call__(self, sample: JointSample | None, overruns_in_a_row: int) -> bool:
        if sample is None:
            return bool(self._faulted)
        now: str | None = None
        node = 0
        for ev in sample.events:
            if isinstance(ev, DriveFault):
                node = ev.node
                self._faulted.add(ev.node)
                now = f"node {ev.node} reported {ev.name}"
            elif isinstance(ev, FaultCleared):
                self._faulted.discard(ev.node)
        states = sample.states
        bad_state = not BAD_STATES.isdisjoint(states)
        if self._faulted or now or bad_state:
            joint = self._arm.joint_of(node) if now else None
            if bad_state and joint is None:
                joint = next(i for i, s in enumerate(states) if s in BAD_STATES)
                now = now or f"drive left the enabled state ({DriveState(states[joint]).name.lower()})"
            self._fire(joint, len(self._faulted), 0, now or f"nodes {sorted(self._faulted)} in fault")
        return bool(self._faulted)


def foreign_detail(ev: Foreign) -> tuple[int | None, str]:
    """The node (None for a broadcast) and what a foreign-commander event proves."""
    if isinstance(ev, ForeignFrame):
        return (ev.node or None), f"frame 0x{ev.arbitration_id:03x} [{ev.data_hex}] sent by another commander"
    if isinstance(ev, ForeignCommand):
        return ev.node, f"node {ev.node} echoes seq bits {ev.seq_echo} the host never sent (newest {ev.last_seq})"
    if isinstance(ev, CommandMismatch):
        return ev.node, (
            f"node {ev.node} applies {ev.applied_nm:.2f} Nm for seq bits {ev.seq_echo}, "
            f"the host sent {ev.sent_nm:.2f} Nm"
        )
    if isinstance(ev, ResetRefused):
        return ev.node, f"node {ev.node} refused a reset or claim without its session"
    return ev.node, f"node {ev.node} enabled without the host asking"


FOREIGN_COMMANDER = register(
    CheckKind(
        key="foreign_commander",
        bit=Check.FOREIGN_COMMANDER,
        options=ForeignCommanderCheck,
        order=20,
        build=lambda options, arm, fire: _ForeignCommander(arm, fire),
    )
)
LINK_LOSS = register(
    CheckKind(
        key="link_loss",
        bit=Check.LINK_LOSS,
        options=LinkLossCheck,
        order=30,
        build=lambda options, arm, fire: _LinkLoss(arm, fire),
    )
)
DRIVE_FAULT = register(
    CheckKind(
        key="drive_fault",
        bit=Check.DRIVE_FAULT,
        options=DriveFaultCheck,
        order=40,
        build=lambda options, arm, fire: _DriveFault(arm, fire),
    )
)
