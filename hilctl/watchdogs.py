"""Host watchdogs: one call per control cycle between the controller and ``ArmDriver.write``.

Each check has a policy: ``off`` (not evaluated), ``warn`` (its ``Check`` bit is set), ``clamp``
(bit set and the torque limited: slew-rate limit, no torque pushing further past a position limit
or along an over-speed motion) or ``trip`` (bit set, the watchdog latches, every later torque is
zero until ``reset()``; the first cause is kept). Whatever the policies, the torque returned is
finite and within each joint's ``torque_limit_nm``: the final saturation is unconditional. Non-finite
state or torque always trips and sends zero. The hot path allocates only a few small arrays.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hilctl.checks import Check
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

if TYPE_CHECKING:
    from hilctl.config.profile import JointConfig, Profile, WatchdogsConfig

Vec = NDArray[np.float64]
# inside the loop every drive must be ENABLED: a drive that dropped to DISABLED (reboot, local stop)
# is a fault too, or the next command's enable flag would re-arm it (the protocol forbids auto-resume)
_BAD_STATES = frozenset({DriveState.DISABLED, DriveState.FAULT, DriveState.SAFE_HOLD, DriveState.TORQUE_OFF})


@dataclass(frozen=True)
class TripInfo:
    """Why the watchdog tripped: the first check with policy ``trip`` that fired."""

    check: Check
    cycle: int
    joint: int | None  # index into the arm's joints, None for whole-arm causes
    value: float
    bound: float
    detail: str

    @property
    def message(self) -> str:
        where = f" joint {self.joint}" if self.joint is not None else ""
        return f"{self.check.key}{where}: {self.detail} (value {self.value:.6g}, bound {self.bound:.6g})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for ``/hil/events`` and the run summary's ``faults``."""
        return {
            "check": self.check.key,
            "cycle": self.cycle,
            "joint": self.joint,
            "value": self.value,
            "bound": self.bound,
            "detail": self.detail,
        }


_NO_MESSAGES: Mapping[Check, str] = MappingProxyType({})
_QUIET = Check(0)  # built once: an enum call per cycle is not free


class Verdict(NamedTuple):
    """One cycle's outcome: the torque to send, the checks that fired, the latched trip if any."""

    tau_nm: Vec
    flags: Check
    trip: TripInfo | None
    # what each fired check saw this cycle (empty, and not allocated, on a quiet cycle)
    messages: Mapping[Check, str] = _NO_MESSAGES

    @property
    def tripped(self) -> bool:
        return self.trip is not None

    @property
    def cause(self) -> str:
        """The latched trip's message ("" when not tripped)."""
        return self.trip.message if self.trip is not None else ""


class Watchdogs:
    """The host-side checks of one arm, configured by the profile's ``watchdogs`` section."""

    def __init__(self, cfg: WatchdogsConfig, joints: Sequence[JointConfig], period_s: float) -> None:
        if not joints:
            raise ValueError("watchdogs need at least one joint")
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.cfg = cfg
        self.n = len(joints)
        self._limit = [float(j.torque_limit_nm) for j in joints]
        margin = cfg.joint_limit.margin_rad
        self._qmin = [j.position_min_rad - margin for j in joints]
        self._qmax = [j.position_max_rad + margin for j in joints]
        self._vmax = [float(j.velocity_limit_rad_s) for j in joints]
        self._period_s = period_s
        self._slew_step = cfg.torque_slew.torque_slew_nm_per_s * period_s
        self._nodes = {j.node_id: i for i, j in enumerate(joints)}
        self.reset()

    @classmethod
    def from_profile(cls, profile: Profile) -> Watchdogs:
        return cls(profile.watchdogs, profile.arm.joints, profile.deployment.period_s)

    @property
    def tripped(self) -> bool:
        return self._trip is not None

    @property
    def trip(self) -> TripInfo | None:
        """The first trip since the last reset (latched)."""
        return self._trip

    def policy(self, check: Check) -> str:
        """The configured policy of ``check``."""
        policy: str = getattr(self.cfg, check.key).policy
        return policy

    def first_time(self, check: Check) -> bool:
        """True in the first cycle (since reset) in which ``check`` fired: log it once."""
        return self.counts[check] == 1

    def reset(self, tau_nm: Vec | None = None) -> None:
        """Clear the latch and counters; ``tau_nm`` is the torque the drives hold now (default 0)."""
        self._trip: TripInfo | None = None
        self._cycle = 0
        self._messages: dict[Check, str] | None = None
        self.counts: dict[Check, int] = dict.fromkeys(Check, 0)  # cycles in which each check fired
        self._lost_nodes: set[int] = set()
        self._faulted_nodes: set[int] = set()
        prev = [0.0] * self.n if tau_nm is None else _floats(tau_nm)
        if len(prev) != self.n or not all(math.isfinite(v) for v in prev):
            raise ValueError(f"reset torque needs {self.n} finite values")
        self._prev: list[float] = prev

    def _fired(self, check: Check, policy: str, joint: int | None, value: float, bound: float, detail: str) -> Check:
        if policy == "trip" and self._trip is None:
            self._trip = TripInfo(check, self._cycle, joint, float(value), float(bound), detail)
        if self._messages is None:
            self._messages = {}
        if check not in self._messages:
            where = f"joint {joint}: " if joint is not None else ""
            self._messages[check] = f"{where}{detail} (value {value:.6g}, bound {bound:.6g})"
        return check

    def check(
        self,
        q: Vec,
        tau_cmd: Vec,
        qdot_est: Vec,
        error: Vec,
        *,
        sample: JointSample | None = None,
        overruns_in_a_row: int = 0,
    ) -> Verdict:
        """Check one cycle and return what may be sent.

        ``q``: measured positions; ``tau_cmd``: the controller's torque; ``qdot_est``: the velocity
        estimate; ``error``: q - q_d; ``sample``: the driver's sample of this cycle (its link
        ``events`` and drive ``states``); ``overruns_in_a_row``: the loop timer's count.
        Works on Python floats: for 2..7 joints that is several times faster than numpy calls.
        """
        cfg = self.cfg
        n = self.n
        self._messages = None
        qs, vs, es, out = _floats(q), _floats(qdot_est), _floats(error), _floats(tau_cmd)
        if not len(qs) == len(vs) == len(es) == len(out) == n or not math.isfinite(
            sum(qs) + sum(vs) + sum(es) + sum(out)
        ):
            return self._finish([0.0] * n, self._non_finite(q, qdot_est, error, tau_cmd))

        flags = _QUIET
        if sample is not None and (
            sample.events or self._lost_nodes or self._faulted_nodes or not _BAD_STATES.isdisjoint(sample.states)
        ):
            flags |= self._link_and_drive(sample.events, sample.states)

        k = cfg.overrun.overrun_k_in_a_row
        if overruns_in_a_row >= k and cfg.overrun.policy != "off":
            flags |= self._fired(
                Check.OVERRUN, cfg.overrun.policy, None, overruns_in_a_row, k, "loop overruns in a row"
            )

        p_track, bound_e = cfg.tracking_error.policy, cfg.tracking_error.tracking_error_rad
        p_slew, p_joint = cfg.torque_slew.policy, cfg.joint_limit.policy
        p_vel, p_bound = cfg.velocity_limit.policy, cfg.torque_bound.policy
        step, prev = self._slew_step, self._prev
        for i in range(n):
            if p_track != "off" and abs(es[i]) > bound_e:
                flags |= self._fired(Check.TRACKING_ERROR, p_track, i, es[i], bound_e, "tracking error beyond bound")
            t = out[i]
            if p_slew != "off" and abs(t - prev[i]) > step:
                flags |= self._fired(
                    Check.TORQUE_SLEW,
                    p_slew,
                    i,
                    (t - prev[i]) / self._period_s,
                    cfg.torque_slew.torque_slew_nm_per_s,
                    "torque slew beyond rate",
                )
                if p_slew == "clamp":
                    t = min(max(t, prev[i] - step), prev[i] + step)
            if p_joint != "off":
                qi = qs[i]
                if qi > self._qmax[i] or qi < self._qmin[i]:
                    high = qi > self._qmax[i]
                    flags |= self._fired(
                        Check.JOINT_LIMIT,
                        p_joint,
                        i,
                        qi,
                        self._qmax[i] if high else self._qmin[i],
                        "joint beyond position limit",
                    )
                    if p_joint == "clamp" and (t > 0 if high else t < 0):
                        t = 0.0
            if p_vel != "off" and abs(vs[i]) > self._vmax[i]:
                flags |= self._fired(
                    Check.VELOCITY_LIMIT, p_vel, i, vs[i], self._vmax[i], "velocity estimate beyond limit"
                )
                if p_vel == "clamp" and t * vs[i] > 0:
                    t = 0.0
            lim = self._limit[i]
            if abs(t) > lim:
                if p_bound != "off":
                    flags |= self._fired(Check.TORQUE_BOUND, p_bound, i, t, lim, "commanded torque beyond tau_N")
                t = lim if t > 0 else -lim  # unconditional
            out[i] = t
        return self._finish(out, flags)

    def _non_finite(self, q: Vec, qdot: Vec, e: Vec, tau: Vec) -> Check:
        for name, arr in (("q", q), ("velocity estimate", qdot), ("tracking error", e), ("torque", tau)):
            a = np.asarray(arr, dtype=float)
            if a.shape != (self.n,):
                return self._fired(
                    Check.NON_FINITE,
                    "trip",
                    None,
                    float(a.size),
                    self.n,
                    f"{name} has {a.size} values for {self.n} joints",
                )
            bad = ~np.isfinite(a)
            if bad.any():
                i = int(np.argmax(bad))
                return self._fired(Check.NON_FINITE, "trip", i, a[i], math.inf, f"{name} is not finite")
        # every value finite but their sum overflowed: values near the float range are not sane
        return self._fired(Check.NON_FINITE, "trip", None, math.inf, math.inf, "values overflow")

    def _link_and_drive(self, events: Sequence[object], states: Sequence[DriveState]) -> Check:
        cfg = self.cfg
        flags = Check(0)
        link_now: str | None = None
        fault_now: str | None = None
        link_node = fault_node = 0  # the node each message names, so the joint reported is that one
        foreign: tuple[int | None, str] | None = None
        for ev in events:
            if isinstance(ev, CommLoss | SeqGap | HeartbeatLost):
                link_node = ev.node
            elif isinstance(ev, DriveFault):
                fault_node = ev.node
            if isinstance(ev, CommLoss):
                self._lost_nodes.add(ev.node)
                link_now = (
                    f"node {ev.node} data {ev.missed_cycles} commands old"
                    if ev.late
                    else f"node {ev.node} silent for {ev.missed_cycles} SYNCs"
                )
            elif isinstance(ev, CommRestored):
                self._lost_nodes.discard(ev.node)
            elif isinstance(ev, SeqGap):
                link_now = f"node {ev.node} seq echo lags by {ev.lag}"
            elif isinstance(ev, HeartbeatLost):
                link_now = f"node {ev.node} heartbeat silent for {ev.silent_s:.3g} s"
            elif isinstance(ev, DriveFault):
                self._faulted_nodes.add(ev.node)
                fault_now = f"node {ev.node} reported {ev.name}"
            elif isinstance(ev, FaultCleared):
                self._faulted_nodes.discard(ev.node)
            elif foreign is None and isinstance(ev, Foreign):
                foreign = _foreign(ev)
        if foreign is not None and cfg.foreign_commander.policy != "off":
            node, detail = foreign
            flags |= self._fired(
                Check.FOREIGN_COMMANDER,
                cfg.foreign_commander.policy,
                self._nodes.get(node) if node is not None else None,
                0 if node is None else node,
                0,
                detail,
            )
        if cfg.link_loss.policy != "off" and (self._lost_nodes or link_now):
            node = link_node if link_now else min(self._lost_nodes)
            detail = link_now or f"node {node} feedback lost"
            flags |= self._fired(
                Check.LINK_LOSS,
                cfg.link_loss.policy,
                self._nodes.get(node) if node is not None else None,
                len(self._lost_nodes),
                0,
                detail,
            )
        bad_state = not _BAD_STATES.isdisjoint(states)
        if cfg.drive_fault.policy != "off" and (self._faulted_nodes or fault_now or bad_state):
            joint = self._nodes.get(fault_node) if fault_now else None
            if bad_state and joint is None:
                joint = next(i for i, s in enumerate(states) if s in _BAD_STATES)
                fault_now = fault_now or f"drive left the enabled state ({DriveState(states[joint]).name.lower()})"
            detail = fault_now or f"nodes {sorted(self._faulted_nodes)} in fault"
            flags |= self._fired(Check.DRIVE_FAULT, cfg.drive_fault.policy, joint, len(self._faulted_nodes), 0, detail)
        return flags

    def _finish(self, out: list[float], flags: Check) -> Verdict:
        if self._trip is not None:
            out = [0.0] * self.n
        self._prev = out
        self._cycle += 1
        if not flags:
            return Verdict(np.array(out), flags, self._trip)
        for check in flags:
            self.counts[check] += 1
        return Verdict(np.array(out), flags, self._trip, self._messages or _NO_MESSAGES)


def _foreign(ev: Foreign) -> tuple[int | None, str]:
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


def _floats(x: Vec | Sequence[float]) -> list[float]:
    """The values as Python floats (cheap for small numpy arrays)."""
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
