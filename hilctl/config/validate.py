"""``hilctl validate`` beyond the schema: what the paper and the hardware let us check before a run.

Errors make a profile unusable (exit 1); warnings are printed and the run may go on.

Errors (the run cannot do what the profile asks):
- the desired trajectory needs more torque than a joint's ``torque_limit_nm`` under the nominal
  model, leaves a joint's position range, or is faster than its velocity limit;
- the ESO's RK4 integration is unstable at the rate (explicit ``substeps`` with |lambda| h > 2.78);
- the bus load for the joint count and rate exceeds 100 %;
- a simulation starts outside the joint limits, or so far from q_d(0) that a ``trip`` tracking-error
  check fires in cycle 0.

Warnings (sufficient conditions of the paper, or risks):
- gain conditions (33), (34), (36) of Theorem 2 / Lemma 1: they are sufficient, not necessary, and
  the paper's own experiment violates (33) (alpha 3 < 23.75 with beta 9);
- the torque budget (37): it fails by orders of magnitude for the paper's own gains (SPEC 3.12),
  so the torque bound is empirical and the final saturation is what guarantees tau_N;
- bus load above 80 %; the true (simulated) plant cannot track q_d within tau_N (SPEC 3.13, the
  paper's non-ideal case as written); controller ``tau_n_nm`` above the joints' limits; the ESO
  needing many sub-steps per cycle; a disabled torque-bound check; a remote Zenoh endpoint.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np

from hilctl import checks
from hilctl.config.loader import LoadedProfile, load_profile
from hilctl.config.profile import Profile
from hilctl.control.conditions import gain_conditions, model_bounds, torque_budget, trajectory_torque
from hilctl.control.eso import linear_poles
from hilctl.control.eso_rbf import cycle_substeps
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams, RobustAdaptiveParams
from hilctl.exceptions import ProfileError
from hilctl_drivers.busload import bus_load
from hilctl_drivers.endpoints import is_loopback
from hilctl_drivers.link import link_kind

Level = Literal["error", "warning"]

_RK4_REAL_AXIS_LIMIT = 2.785
_MAX_SUBSTEPS_BEFORE_WARNING = 50
_BUS_WARN, _BUS_ERROR = 0.80, 1.00


@dataclass(frozen=True)
class Issue:
    """One problem: its severity, the profile field it concerns, what is wrong."""

    level: Level
    path: str
    message: str


@dataclass(frozen=True)
class MarginItem:
    """One checked inequality ``value relation bound``; ``level`` is what a failure counts as."""

    name: str
    value: float
    relation: str
    bound: float
    ok: bool
    level: Level
    path: str

    @property
    def margin(self) -> float:
        """Positive when the inequality holds, by how much."""
        return self.value - self.bound if self.relation in (">", ">=") else self.bound - self.value


@dataclass
class ValidationReport:
    """Everything ``validate`` found; ``ok`` when there is no error."""

    source: str
    errors: list[Issue] = field(default_factory=list)
    warnings: list[Issue] = field(default_factory=list)
    margins: list[MarginItem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors

    def add(self, level: Level, path: str, message: str) -> None:
        (self.errors if level == "error" else self.warnings).append(Issue(level, path, message))

    def margin(
        self, name: str, value: float, relation: str, bound: float, level: Level, path: str, why: str = ""
    ) -> MarginItem:
        """Record an inequality; a failing one is also added as an error or warning."""
        ok = {">": value > bound, ">=": value >= bound, "<=": value <= bound, "<": value < bound}[relation]
        item = MarginItem(name, float(value), relation, float(bound), bool(ok), level, path)
        self.margins.append(item)
        if not ok:
            self.add(
                level,
                path,
                f"{name} fails: {value:.4g} {relation} {bound:.4g} does not hold" + (f"; {why}" if why else ""),
            )
        return item

    def lines(self, level: Level) -> list[str]:
        """``FILE: field.path: reason`` lines of one severity."""
        issues = self.errors if level == "error" else self.warnings
        return [f"{self.source}: {i.path}: {i.message}" for i in issues]

    def raise_for_errors(self) -> None:
        """ProfileError listing every error (the same format as schema errors)."""
        if self.errors:
            raise ProfileError("\n".join(self.lines("error")))

    def format(self) -> str:
        """Human-readable report: errors, warnings, then every margin."""
        out = [
            f"{self.source}: {'valid' if self.ok else 'INVALID'} "
            f"({len(self.errors)} errors, {len(self.warnings)} warnings)"
        ]
        out += [f"error: {line}" for line in self.lines("error")]
        out += [f"warning: {line}" for line in self.lines("warning")]
        if self.margins:
            out.append("margins:")
            for m in self.margins:
                mark = "ok  " if m.ok else ("FAIL" if m.level == "error" else "warn")
                out.append(f"  {mark} {m.name}: {m.value:.4g} {m.relation} {m.bound:.4g} (margin {m.margin:+.4g})")
        return "\n".join(out)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (``hilctl validate --json``)."""
        return {
            "source": self.source,
            "valid": self.ok,
            "errors": [asdict(i) for i in self.errors],
            "warnings": [asdict(i) for i in self.warnings],
            "margins": [{**asdict(m), "margin": m.margin} for m in self.margins],
        }


def validate(loaded: LoadedProfile) -> ValidationReport:
    """Run every check on a loaded (schema-valid) profile."""
    p = loaded.profile
    report = ValidationReport(str(loaded.source_path))
    _trajectory(p, report)
    _controller(p, report)
    _bus(p, report)
    _sim(p, report)
    _watchdogs_and_network(p, report)
    return report


#: wall time of one RK4 sub-step of the controller's integration, per core: measured with
#: ``bench/bench_control.py``'s setup on this project's 2-core VM under load (quiet: about 4x less)
SUBSTEP_COST_S = {"compiled": 6e-6, "reference": 70e-6}
#: share of the period the controller's integration may take before the profile is refused
CYCLE_COST_BUDGET = 0.5
#: the feasibility sweep along q_d takes at most this many samples, whatever the duration
MAX_TRAJECTORY_SAMPLES = 100_000


def _trajectory_step_s(horizon_s: float) -> float:
    """5 ms, or coarser so a long horizon stays within ``MAX_TRAJECTORY_SAMPLES`` (bounded time)."""
    return max(5e-3, horizon_s / MAX_TRAJECTORY_SAMPLES)


def _horizon_s(p: Profile) -> float:
    """Enough of q_d to see its peaks: the run, at most one period of the slowest sinusoid."""
    omegas = [w for w in p.trajectory.omega_rad_s if w > 0]
    longest = 2 * math.pi / min(omegas) if omegas else 1.0
    return min(p.deployment.duration_s, longest)


def _trajectory(p: Profile, report: ValidationReport) -> None:
    traj = p.trajectory.sinusoid()
    horizon = _horizon_s(p)
    peaks = trajectory_torque(
        TwoLinkModel(p.nominal_params()), traj, horizon, 1.0, dt_s=_trajectory_step_s(horizon)
    ).peak_nm
    bv, _ = traj.bounds()
    for i, j in enumerate(p.arm.joints):
        report.margin(
            f"nominal torque along q_d, {j.name}",
            peaks[i],
            "<=",
            j.torque_limit_nm,
            "error",
            f"arm.joints.{i}.torque_limit_nm",
            "no controller can track q_d within tau_N",
        )
        lo = p.trajectory.offset_rad[i] - abs(p.trajectory.amplitude_rad[i])
        hi = p.trajectory.offset_rad[i] + abs(p.trajectory.amplitude_rad[i])
        report.margin(
            f"q_d min, {j.name}",
            lo,
            ">=",
            j.position_min_rad,
            "error",
            f"trajectory.offset_rad.{i}",
            "q_d leaves the joint's position range",
        )
        report.margin(
            f"q_d max, {j.name}",
            hi,
            "<=",
            j.position_max_rad,
            "error",
            f"trajectory.offset_rad.{i}",
            "q_d leaves the joint's position range",
        )
        report.margin(
            f"|qdot_d| max, {j.name}",
            float(bv[i]),
            "<=",
            j.velocity_limit_rad_s,
            "error",
            f"trajectory.omega_rad_s.{i}",
            "q_d is faster than the joint's velocity limit",
        )


def _controller(p: Profile, report: ValidationReport) -> None:
    c = p.controller
    if isinstance(c, (EsoRbfParams, RobustAdaptiveParams)):
        _eso_integration(c, p.deployment.period_s, report)
    if not isinstance(c, EsoRbfParams):
        return
    traj = p.trajectory.sinusoid()
    bounds = model_bounds(TwoLinkModel(p.nominal_params()))
    gains = gain_conditions(c, traj, bounds)
    why = "a sufficient condition of Theorem 2 / Lemma 1 (the run may still converge)"
    for m, path in zip(gains.items, ("controller.alpha", "controller.K1", "controller.K2", "controller.K2")):
        report.margin(m.name, m.value, m.relation, m.bound, "warning", path, why)
    budget = torque_budget(c, traj, bounds)
    before = len(report.warnings)
    items = [
        report.margin(m.name, m.value, m.relation, m.bound, "warning", f"controller.iota.{i}")
        for i, m in enumerate(budget.per_joint)
    ]
    del report.warnings[before:]  # said once below, for every failing joint
    failing = [(i, m) for i, m in enumerate(items) if not m.ok]
    if failing:  # one line for every joint: it holds for the paper's own gains (SPEC 3 item 12)
        report.add(
            "warning",
            "controller.iota",
            "(37) torque bound not guaranteed: "
            + ", ".join(f"iota_{i + 1} {m.value:.4g} <= {m.bound:.4g} fails" for i, m in failing)
            + "; the final saturation to tau_N still holds (SPEC 3 item 12)",
        )
    for i, limit in enumerate(p.arm.torque_limits_nm):
        report.margin(
            f"controller tau_n_nm <= joint {i} torque limit",
            c.tau_n_nm,
            "<=",
            limit,
            "warning",
            f"arm.joints.{i}.torque_limit_nm",
            "the NN budget iota * tau_N assumes more torque than this joint's drive gets",
        )


def _eso_integration(c: EsoRbfParams | RobustAdaptiveParams, period_s: float, report: ValidationReport) -> None:
    lam = float(np.abs(linear_poles(c)).max())
    n_sub = cycle_substeps(c, period_s)  # the runtime's own count (chi's rate included)
    report.margin(
        "ESO RK4 step |lambda| h",
        lam * period_s / n_sub,
        "<=",
        _RK4_REAL_AXIS_LIMIT,
        "error",
        "controller.substeps",
        f"the observer diverges at this rate with {n_sub} sub-steps "
        f"(l = {c.l:g}); use substeps: auto or more sub-steps",
    )
    report.margin(
        "ESO RK4 sub-steps per cycle",
        n_sub,
        "<=",
        _MAX_SUBSTEPS_BEFORE_WARNING,
        "warning",
        "controller.l",
        "the observer costs many sub-steps per cycle; the loop may overrun",
    )
    cost_s = n_sub * SUBSTEP_COST_S[c.core]
    report.margin(
        "controller cost per cycle (s), estimated",
        cost_s,
        "<=",
        CYCLE_COST_BUDGET * period_s,
        "error",
        "controller.substeps"
        if c.substeps != "auto"
        else "controller.K2"
        if isinstance(c, EsoRbfParams)
        else "controller.l",
        f"{n_sub} RK4 sub-steps per cycle cost about {cost_s * 1e3:.3g} ms with the {c.core} core, over "
        f"{CYCLE_COST_BUDGET:.0%} of the {period_s * 1e3:g} ms period: the loop could never keep its rate",
    )


def _bus(p: Profile, report: ValidationReport) -> None:
    # the link kind says which CAN bus its frames cross (a virtual arm's: a classic 1 Mbit/s one,
    # judged as the real arm's would be); a link without a CAN bus has no bus load
    wire = link_kind(p.link.kind).wire(p.link)
    if wire is None:
        return
    field = wire.field
    load = bus_load(p.n_joints, p.deployment.rate_hz, wire.bitrate, wire.fd)
    where = (
        f"{p.n_joints} joints at {p.deployment.rate_hz:g} Hz on classic CAN at {wire.bitrate / 1e6:g} Mbit/s "
        f"({p.link.kind} link)"
    )
    item = report.margin(
        "bus load",
        load,
        "<=",
        _BUS_ERROR,
        "error",
        field,
        f"{where}: the bus cannot carry the rate; lower deployment.rate_hz",
    )
    if item.ok and load > _BUS_WARN:
        report.add("warning", field, f"bus load {load:.0%} for {where} is above 80 %")


def _sim(p: Profile, report: ValidationReport) -> None:
    if p.sim is None:
        return
    traj = p.trajectory.sinusoid()
    q0 = p.sim.q0_rad if p.sim.q0_rad is not None else tuple(traj(0.0)[0])
    for i, j in enumerate(p.arm.joints):
        if not j.position_min_rad <= q0[i] <= j.position_max_rad:
            report.add(
                "error",
                f"sim.q0_rad.{i}",
                f"{q0[i]:g} rad is outside {j.name}'s position limits [{j.position_min_rad:g}, {j.position_max_rad:g}]",
            )
    if p.true_params() != p.nominal_params():
        horizon = _horizon_s(p)
        peaks = trajectory_torque(
            TwoLinkModel(p.true_params()), traj, horizon, 1.0, dt_s=_trajectory_step_s(horizon)
        ).peak_nm
        for i, j in enumerate(p.arm.joints):
            report.margin(
                f"true-plant torque along q_d, {j.name}",
                peaks[i],
                "<=",
                j.torque_limit_nm,
                "warning",
                "sim.mass_scale",
                "the simulated plant cannot track q_d within tau_N (SPEC 3 item 13)",
            )


def _watchdogs_and_network(p: Profile, report: ValidationReport) -> None:
    for check in checks.kinds().values():
        for severity, path, message in check.findings(p.watchdogs.of(check), p):
            report.add(severity, path, message)
    wire = link_kind(p.link.kind).wire(p.link)
    if wire is None:
        return
    for path, message in wire.warnings:
        report.add("warning", path, message)
    for kind, endpoints in wire.endpoints:
        for i, ep in enumerate(endpoints):
            if not is_loopback(ep):
                report.add(
                    "warning", f"{kind}.{i}", f"{ep} is not loopback: remote operation is reachable from the network"
                )


def check_profile(name_or_path: str, overrides: tuple[str, ...] = ()) -> tuple[LoadedProfile, ValidationReport]:
    """Load and validate; raise ``ProfileError`` on schema errors or validation errors."""
    loaded = load_profile(name_or_path, overrides)
    report = validate(loaded)
    report.raise_for_errors()
    return loaded, report
