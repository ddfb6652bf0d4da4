"""Host watchdogs: one call per control cycle between the controller and ``ArmDriver.write``.

The checks are the registered ones (``hilctl.checks``): at construction every check whose policy
is not ``off`` builds its evaluator, and ``check`` runs them in one pass. On a cycle within every
joint check's bounds and the final saturation's (one test over all inputs laid end to end, on
bounds clipped to where no sum of them can overflow: it proves them finite too) the torque goes out
as computed; only a joint outside some bound walks the joint checks, in order, each
seeing the torque the one before left.

Each check has a policy: ``off`` (not evaluated), ``warn`` (its bit is set), ``clamp``
(bit set and the torque limited: slew-rate limit, no torque pushing further past a position limit
or along an over-speed motion) or ``trip`` (bit set, the watchdog latches, every later torque is
zero until ``reset()``; the first cause is kept). Whatever the policies, the torque returned is
finite and within each joint's ``torque_limit_nm``: the final saturation is unconditional. Non-finite
state or torque, or a torque a joint check left non-finite, always trips ``non_finite`` and sends
zero. The hot path allocates only a few small arrays.

The quiet test is also offered as arrays (``quiet_region``), for a caller that runs it fused with
the control law (the compiled controllers' bound compute): a cycle it finds quiet goes through
``check_quiet``, which runs only what a quiet cycle of ``check`` runs (the arm checks) and returns
the same verdict.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from operator import le, sub
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hilctl import checks
from hilctl.checks import ArmCheck, ArmFacts, CheckKind, Fire, GuardCheck, JointCheck
from hilctl.checks.base import Input
from hilctl_drivers.base import DriveState, JointSample

if TYPE_CHECKING:
    from hilctl.checks.base import WatchdogsFields
    from hilctl.config.profile import JointConfig, Profile

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class TripInfo:
    """Why the watchdog tripped: the first check with policy ``trip`` that fired."""

    check: str  # the check's key
    cycle: int
    joint: int | None  # index into the arm's joints, None for whole-arm causes
    value: float
    bound: float
    detail: str

    @property
    def message(self) -> str:
        where = f" joint {self.joint}" if self.joint is not None else ""
        return f"{self.check}{where}: {self.detail} (value {self.value:.6g}, bound {self.bound:.6g})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for ``/hil/events`` and the run summary's ``faults``."""
        return {
            "check": self.check,
            "cycle": self.cycle,
            "joint": self.joint,
            "value": self.value,
            "bound": self.bound,
            "detail": self.detail,
        }


_NO_MESSAGES: Mapping[str, str] = MappingProxyType({})


class Verdict(NamedTuple):
    """One cycle's outcome: the torque to send, the checks that fired, the latched trip if any."""

    tau_nm: Vec
    flags: int  # the fired checks' bits (``CheckKind.bit``)
    trip: TripInfo | None
    # what each fired check (by key) saw this cycle (empty, and not allocated, on a quiet cycle)
    messages: Mapping[str, str] = _NO_MESSAGES

    @property
    def tripped(self) -> bool:
        return self.trip is not None

    @property
    def cause(self) -> str:
        """The latched trip's message ("" when not tripped)."""
        return self.trip.message if self.trip is not None else ""


class Watchdogs:
    """The host-side checks of one arm, configured by the profile's ``watchdogs`` section."""

    def __init__(self, cfg: WatchdogsFields, joints: Sequence[JointConfig], period_s: float) -> None:
        if not joints:
            raise ValueError("watchdogs need at least one joint")
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.cfg = cfg
        self.n = len(joints)
        self._limit = [float(j.torque_limit_nm) for j in joints]
        arm = ArmFacts(
            torque_limit_nm=tuple(self._limit),
            position_min_rad=tuple(float(j.position_min_rad) for j in joints),
            position_max_rad=tuple(float(j.position_max_rad) for j in joints),
            velocity_limit_rad_s=tuple(float(j.velocity_limit_rad_s) for j in joints),
            node_ids=tuple(j.node_id for j in joints),
            period_s=period_s,
        )
        # the checks the section has (a check registered after the profile model was built is not)
        self.kinds = {key: checks.get(key) for key in type(cfg).model_fields}
        #: (key, bit) of every check, bits as plain ints (IntFlag's & is slow)
        self.bits = tuple((key, int(kind.bit)) for key, kind in self.kinds.items())
        guards: list[GuardCheck] = []
        whole: list[ArmCheck] = []
        chain: list[JointCheck] = []
        for kind in sorted(self.kinds.values(), key=lambda k: k.order):
            options = cfg.of(kind)
            if options.policy == "off":
                continue
            evaluator = kind.build(options, arm, self._firer(kind, options.policy))
            if isinstance(evaluator, GuardCheck):
                guards.append(evaluator)
            elif isinstance(evaluator, ArmCheck):
                whole.append(evaluator)
            elif evaluator.bounds():
                chain.append(evaluator)
            else:  # the core calls a joint check only outside its bounds: this one would never run
                raise ValueError(f"watchdog check {kind.key!r}: its JointCheck.bounds() is empty")
        self._guards, self._whole, self._chain = tuple(guards), tuple(whole), tuple(chain)
        self._chain_calls = tuple(c.joint for c in chain)
        # a torque the joint checks left non-finite (a plugin's NaN) trips as non_finite's own cause
        self._fire_non_finite = self._firer(checks.get("non_finite"), "trip")
        self._lower, self._upper, self._slew = _quiet_region(chain, self._limit)
        # the quiet region within +-sane: a cycle inside it is finite and its sum cannot overflow
        sane = sys.float_info.max / (len(self._lower) + 1)
        self._quiet_lower = [max(lo, -sane) for lo in self._lower]
        self._quiet_upper = [min(hi, sane) for hi in self._upper]
        self._enabled = (DriveState.ENABLED,) * self.n
        self._prev_nm = np.zeros(self.n)  # the last verdict's torque (the slew's base), kept in place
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

    def policy(self, check: str) -> str:
        """The configured policy of the check with key ``check``."""
        return str(self.cfg.of(self.kinds[check]).policy)

    def first_time(self, check: str) -> bool:
        """True in the first cycle (since reset) in which ``check`` (a key) fired: log it once."""
        return self.counts[check] == 1

    def reset(self, tau_nm: Vec | None = None) -> None:
        """Clear the latch and counters; ``tau_nm`` is the torque the drives hold now (default 0)."""
        self._trip: TripInfo | None = None
        self._cycle = 0
        self._flags = 0
        self._sticky = False
        self._messages: dict[str, str] | None = None
        self.counts: dict[str, int] = dict.fromkeys(self.kinds, 0)  # cycles in which each check fired
        for c in (*self._guards, *self._whole, *self._chain):
            c.reset()
        prev = [0.0] * self.n if tau_nm is None else _floats(tau_nm)
        if len(prev) != self.n or not all(math.isfinite(v) for v in prev):
            raise ValueError(f"reset torque needs {self.n} finite values")
        self._prev_nm[:] = prev

    def quiet_region(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``check``'s quiet test as arrays: (2, m) lower and upper bounds over q, qdot_est, e, tau laid
        end to end, then tau - prev when a check bounds the slew (m = 5n, else 4n); and prev, the
        torque of the last verdict, an array this object keeps current. Inputs all within them are
        finite, fire no joint check and need no saturation: ``check_quiet`` takes such a cycle."""
        return np.array([self._quiet_lower, self._quiet_upper]), self._prev_nm

    def _firer(self, kind: CheckKind[Any], policy: str) -> Fire:
        """The ``fire`` callback of one check: its bit, its first message this cycle, a latched trip."""
        key, bit, trips = kind.key, int(kind.bit), policy == "trip"

        def fire(joint: int | None, value: float, bound: float, detail: str) -> None:
            self._flags |= bit
            if trips and self._trip is None:
                self._trip = TripInfo(key, self._cycle, joint, float(value), float(bound), detail)
            if self._messages is None:
                self._messages = {}
            if key not in self._messages:
                where = f"joint {joint}: " if joint is not None else ""
                self._messages[key] = f"{where}{detail} (value {value:.6g}, bound {bound:.6g})"

        return fire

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
        """
        n = self.n
        self._messages = None
        self._flags = 0
        array = np.ndarray
        if type(q) is array and type(qdot_est) is array and type(error) is array and type(tau_cmd) is array:
            qs, vs, es, out = q.tolist(), qdot_est.tolist(), error.tolist(), tau_cmd.tolist()  # the loop's case
        else:
            qs, vs, es, out = _floats(q), _floats(qdot_est), _floats(error), _floats(tau_cmd)
        prev = self._prev_nm.tolist()
        x = [*qs, *vs, *es, *out, *map(sub, out, prev)] if self._slew else [*qs, *vs, *es, *out]
        sized = len(qs) == len(vs) == len(es) == len(out) == n
        # the quiet cycle: one test says finite (no sum to take) and within every bound
        quiet = sized and all(map(le, self._quiet_lower, x)) and all(map(le, x, self._quiet_upper))
        if not quiet and (not sized or not math.isfinite(sum(qs) + sum(vs) + sum(es) + sum(out))):
            for guard in self._guards:
                guard.explain(q, qdot_est, error, tau_cmd)
            return self._finish(np.zeros(n))

        self._judge_arm(sample, overruns_in_a_row)
        if quiet or (all(map(le, self._lower, x)) and all(map(le, x, self._upper))):
            return self._finish(np.array(out))  # within every bound (the final saturation's too): nothing fires
        limit, chain = self._limit, self._chain_calls
        for i in sorted({k % n for k, (lo, v, hi) in enumerate(zip(self._lower, x, self._upper)) if not lo <= v <= hi}):
            t = out[i]
            for joint in chain:
                t = joint(i, t, qs, vs, es, prev)
            lim = limit[i]
            if not abs(t) <= lim:  # unconditional; NaN fails this test too
                if math.isfinite(t):
                    t = lim if t > 0 else -lim
                else:
                    self._fire_non_finite(i, t, math.inf, "torque is not finite after the joint checks")
                    t = 0.0
            out[i] = t
        return self._finish(np.array(out))

    def check_quiet(self, tau_cmd: Vec, *, sample: JointSample | None = None, overruns_in_a_row: int = 0) -> Verdict:
        """``check`` of a cycle whose inputs the caller found within ``quiet_region()`` (the bounds
        and the prev it returns, as they stand now): no joint check can fire and the torque is
        within its limits, so only the arm checks run. The caller's test is the safety case here:
        give this nothing else."""
        self._messages = None
        self._flags = 0
        self._judge_arm(sample, overruns_in_a_row)
        return self._finish(tau_cmd.copy())

    def _judge_arm(self, sample: JointSample | None, overruns_in_a_row: int) -> None:
        """The arm checks, on a cycle where something happened or one of them holds a condition."""
        if (
            overruns_in_a_row
            or self._sticky
            or (sample is not None and (sample.events or sample.states != self._enabled))
        ):
            sticky = False
            for whole in self._whole:
                sticky |= whole(sample, overruns_in_a_row)
            self._sticky = sticky

    def _finish(self, tau: Vec) -> Verdict:
        """The verdict on ``tau``, a new array it keeps (zeroed once tripped)."""
        if self._trip is not None:
            tau[:] = 0.0
        np.copyto(self._prev_nm, tau)
        self._cycle += 1
        flags = self._flags
        if not flags:
            return Verdict(tau, flags, self._trip)
        counts = self.counts
        for key, bit in self.bits:
            if flags & bit:
                counts[key] += 1
        return Verdict(tau, flags, self._trip, self._messages or _NO_MESSAGES)


_INPUTS: tuple[Input, ...] = ("q", "qdot", "e", "tau", "slew")


def _quiet_region(chain: Sequence[JointCheck], limit: list[float]) -> tuple[list[float], list[float], bool]:
    """Every joint check's bounds, and the final saturation's, as flat lower and upper lists over
    the cycle's inputs laid end to end (q, qdot, e, tau, then slew if a check bounds it)."""
    n = len(limit)
    lower = [-math.inf] * (len(_INPUTS) * n)
    upper = [math.inf] * (len(_INPUTS) * n)
    tau = _INPUTS.index("tau") * n
    lower[tau : tau + n] = [-lim for lim in limit]
    upper[tau : tau + n] = limit
    for check in chain:
        for bound in check.bounds():
            at = _INPUTS.index(bound.input) * n
            for i in range(n):
                lower[at + i] = max(lower[at + i], bound.lower[i])
                upper[at + i] = min(upper[at + i], bound.upper[i])
    slew = any(b.input == "slew" for c in chain for b in c.bounds())
    size = len(_INPUTS) * n if slew else (len(_INPUTS) - 1) * n
    return lower[:size], upper[:size], slew


def _floats(x: Vec | Sequence[float]) -> list[float]:
    """The values as Python floats (cheap for small numpy arrays)."""
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
