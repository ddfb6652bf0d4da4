"""The paper's cases and claims as data (``cases.yaml``, ``claims.yaml`` beside this module).

The data files are validated here (unknown keys and wrong types are ``CampaignError``s), so a claim
or a case is added by editing YAML, not code.
"""

from __future__ import annotations

import importlib.resources
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from hilctl.campaign.points import Point, Reading
from hilctl.exceptions import CampaignError

Quantity = Literal["error", "torque", "nn_norm", "velocity_error", "cost"]
#: reproduce's default --duration: a run with its own length runs it in full from here on
FULL_DURATION_S = 30.0
Relation = Literal["<", "<=", ">", ">="]


class _Data(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FigureSpec(_Data):
    # the paper's figure number(s) the PNG is named after; None = a figure the paper does not have
    number: str | None
    # what is plotted per joint
    quantity: Quantity
    # the case's runs drawn (None: every run)
    runs: tuple[str, ...] | None = None


class RunSpec(_Data):
    # legend text
    label: str
    # shipped profile name (or path) the run starts from
    profile: str
    # named override lists of cases.yaml, applied first
    presets: tuple[str, ...] = ()
    # the run's own --set overrides
    set: tuple[str, ...] = ()
    # the readings this run is computed in (None: every reading reproduce runs)
    readings: tuple[Reading, ...] | None = None
    # a fixed length (Fig. 3's 100 s) instead of --duration; scaled by --duration/30 below 30 s
    duration_s: float | None = None

    def length_s(self, duration_s: float) -> float:
        if self.duration_s is None:
            return duration_s
        return self.duration_s * min(1.0, duration_s / FULL_DURATION_S)


class CaseSpec(_Data):
    title: str
    figures: tuple[FigureSpec, ...] = ()
    runs: dict[str, RunSpec]


class Cases(_Data):
    presets: dict[str, tuple[str, ...]] = {}
    cases: dict[str, CaseSpec]

    @model_validator(mode="after")
    def _presets_exist(self) -> Cases:
        for name, case in self.cases.items():
            for run_name, run in case.runs.items():
                if missing := set(run.presets) - set(self.presets):
                    raise ValueError(f"{name}/{run_name}: unknown presets {sorted(missing)}")
        return self

    def run_keys(self) -> list[str]:
        return [f"{c}/{r}" for c, case in self.cases.items() for r in case.runs]

    def overrides(self, case: str, run: str) -> tuple[str, ...]:
        spec = self.cases[case].runs[run]
        return (*(o for p in spec.presets for o in self.presets[p]), *spec.set)

    def run(self, key: str) -> RunSpec:
        case, run = key.split("/")
        return self.cases[case].runs[run]

    def readings_of(self, key: str, readings: tuple[Reading, ...]) -> tuple[Reading, ...]:
        own = self.run(key).readings
        return readings if own is None else tuple(r for r in readings if r in own)

    def points(
        self, duration_s: float, readings: tuple[Reading, ...], extra: tuple[str, ...] = (), seed: int | None = None
    ) -> list[tuple[str, Point]]:
        """(run key, point) of every run of every case in each of its readings, keeping their series.

        ``extra`` overrides (reproduce's ``--set``) apply after the run's own; ``seed`` sets
        ``sim.seed`` and names the points ``KEY.sN``.
        """
        out: list[tuple[str, Point]] = []
        for key in self.run_keys():
            case, run = key.split("/")
            spec = self.run(key)
            overrides = (*self.overrides(case, run), *extra, f"deployment.duration_s={spec.length_s(duration_s)!r}")
            if seed is not None:
                overrides = (*overrides, f"sim.seed={seed}")
            for r in self.readings_of(key, readings):
                name = point_key(key, r) + (f".s{seed}" if seed is not None else "")
                out.append((key, Point(name, spec.profile, overrides, r, keep_series=True)))
        return out


class Check(_Data):
    runs: tuple[str, ...]
    metric: str
    # a window label of metrics.json, "all", or "last" (the last window the run reached)
    window: str
    relation: Relation
    bound: float | None = None
    # compare against this run's value of the same metric and window instead of a fixed bound
    versus: str | None = None
    # the reading the verdict rests on (the others stand beside it)
    reading: Reading = "continuous"

    @model_validator(mode="after")
    def _one_reference(self) -> Check:
        if (self.bound is None) == (self.versus is None):
            raise ValueError("a check needs exactly one of bound and versus")
        return self


class Claim(_Data):
    id: str
    source: str
    claim: str
    check: Check | None = None
    not_rerunnable: str | None = None
    # a convention the paper leaves open, judged too: name -> {run key: the run under it}
    conventions: dict[str, dict[str, str]] = {}
    # why the claim cannot be judged here (its case is infeasible, or it cannot pass): numbers, no verdict
    ill_posed: str | None = None

    @model_validator(mode="after")
    def _check_or_why(self) -> Claim:
        if (self.check is None) == (self.not_rerunnable is None):
            raise ValueError(f"{self.id}: give a check or not_rerunnable, not both")
        return self

    def checks(self) -> dict[str, Check]:
        """The check under the default convention ("as run") and under each named one."""
        if self.check is None:
            return {}
        out = {"": self.check}
        for name, swap in self.conventions.items():
            c = self.check
            out[name] = c.model_copy(
                update={
                    "runs": tuple(swap.get(r, r) for r in c.runs),
                    "versus": swap.get(c.versus, c.versus) if c.versus else None,
                }
            )
        return out


class Claims(_Data):
    # YAML anchors the claims refer to (conventions, reasons): not read otherwise
    shared: dict[str, Any] = {}
    claims: tuple[Claim, ...]


def point_key(run_key: str, reading: Reading) -> str:
    """A run's point key (and MCAP stem): ``nominal.proposed.sampled``."""
    return f"{run_key.replace('/', '.')}.{reading}"


def _load_yaml(name: str) -> object:
    text = importlib.resources.files("hilctl.campaign").joinpath(name).read_text(encoding="utf-8")
    return yaml.safe_load(text)


def load_cases() -> Cases:
    try:
        return Cases.model_validate(_load_yaml("cases.yaml"))
    except ValidationError as exc:
        raise CampaignError(f"cases.yaml: {exc}") from None


def load_claims(cases: Cases) -> Claims:
    """The claims, each of whose runs must be a case's run."""
    try:
        claims = Claims.model_validate(_load_yaml("claims.yaml"))
    except ValidationError as exc:
        raise CampaignError(f"claims.yaml: {exc}") from None
    known = set(cases.run_keys())
    for c in claims.claims:
        for check in c.checks().values():
            refs = {*check.runs, *([check.versus] if check.versus else [])}
            if unknown := refs - known:
                raise CampaignError(f"claims.yaml: {c.id}: unknown runs {sorted(unknown)}")
    return claims
