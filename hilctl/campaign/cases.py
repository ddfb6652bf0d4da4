"""The paper's cases and claims as data (``cases.yaml``, ``claims.yaml`` beside this module).

The data files are validated here (unknown keys and wrong types are ``CampaignError``s), so a claim
or a case is added by editing YAML, not code.
"""

from __future__ import annotations

import importlib.resources
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from hilctl.campaign.points import Point, Reading
from hilctl.exceptions import CampaignError

Quantity = Literal["error", "torque", "nn_norm", "velocity_error"]
Relation = Literal["<", "<=", ">", ">="]


class _Data(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FigureSpec(_Data):
    # the paper's figure number(s) the PNG is named after; None = a figure the paper does not have
    number: str | None
    # what is plotted per joint
    quantity: Quantity


class RunSpec(_Data):
    # legend text
    label: str
    # shipped profile name (or path) the run starts from
    profile: str
    # named override lists of cases.yaml, applied first
    presets: tuple[str, ...] = ()
    # the run's own --set overrides
    set: tuple[str, ...] = ()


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

    def points(self, duration_s: float, readings: tuple[Reading, ...]) -> list[Point]:
        """Every run of every case in every reading, ``duration_s`` long, keeping their series."""
        out: list[Point] = []
        for key in self.run_keys():
            case, run = key.split("/")
            overrides = (*self.overrides(case, run), f"deployment.duration_s={duration_s!r}")
            out.extend(
                Point(point_key(key, r), self.cases[case].runs[run].profile, overrides, r, keep_series=True)
                for r in readings
            )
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

    @model_validator(mode="after")
    def _check_or_why(self) -> Claim:
        if (self.check is None) == (self.not_rerunnable is None):
            raise ValueError(f"{self.id}: give a check or not_rerunnable, not both")
        return self


class Claims(_Data):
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
        if c.check is not None:
            refs = {*c.check.runs, *([c.check.versus] if c.check.versus else [])}
            if unknown := refs - known:
                raise CampaignError(f"claims.yaml: {c.id}: unknown runs {sorted(unknown)}")
    return claims
