"""A sweep's YAML spec and its expansion into points (profile field values x seeds).

Parameters are ``--set`` paths. ``grid`` takes every combination, ``lists`` steps its paths together
(equal lengths), ``random`` draws ``n`` values per path from its own seeded generator; the three
multiply, then every seed of ``seeds`` (``sim.seed``) is run for each. See docs/sweeps.md.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hilctl.campaign.points import Reading
from hilctl.exceptions import CampaignError

Value = Any  # a YAML scalar, list or mapping: what --set accepts


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Draw(_Spec):
    """One random parameter: uniform or log-uniform on [lo, hi], or a choice among values."""

    uniform: tuple[float, float] | None = None
    loguniform: tuple[float, float] | None = None
    choice: tuple[Value, ...] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> Draw:
        if sum(x is not None for x in (self.uniform, self.loguniform, self.choice)) != 1:
            raise ValueError("give exactly one of uniform, loguniform, choice")
        if self.loguniform is not None and min(self.loguniform) <= 0:
            raise ValueError("loguniform bounds must be > 0")
        return self

    def sample(self, rng: np.random.Generator) -> Value:
        if self.uniform is not None:
            return float(rng.uniform(*self.uniform))
        if self.loguniform is not None:
            lo, hi = np.log(self.loguniform)
            return float(np.exp(rng.uniform(lo, hi)))
        assert self.choice is not None
        return self.choice[int(rng.integers(len(self.choice)))]


class RandomDraws(_Spec):
    # draws (each one point before seeds)
    n: int = Field(ge=1, le=100_000)
    # seed of the draws (not of the simulation): the same spec gives the same points
    seed: int = Field(0, ge=0)
    params: dict[str, Draw]


class MapSpec(_Spec):
    """A PNG of ``metric`` (worst joint, mean over the other parameters and seeds) over x and y."""

    x: str
    y: str
    metric: str = "steady_rmse_rad"


class BandSpec(_Spec):
    """A PNG of ``metric`` (worst joint) against ``x``: per ``group`` value (e.g. the controller), the
    mean and its 95 % interval over the points in each of ``bins`` equal bins of x (a Monte-Carlo)."""

    x: str
    metric: str = "steady_rmse_rad"
    group: str | None = None
    bins: int = Field(5, ge=1, le=100)


class SearchSpec(_Spec):
    """Keep points whose gains satisfy conditions (33)-(37) and whose ``metric`` is at most ``max``."""

    # skip (do not run) points whose gains fail the conditions
    skip_failing: bool = False
    # the tracking criterion: worst joint's value of this summary metric
    metric: str = "steady_rmse_rad"
    max: float = Field(gt=0)


class SweepSpec(_Spec):
    # names the output folder and the points' MCAP files
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
    # shipped profile name or path (relative to the spec file)
    profile: str
    # sampled = lock-step deployment through the whole stack; zoh = the zero-order-hold harness;
    # continuous = controller inside the plant ODE (hilctl_sim.continuous)
    reading: Reading = "sampled"
    # simulated seconds per point (None: the profile's)
    duration_s: float | None = Field(None, gt=0)
    # seconds left out of steady_* metrics
    settle_s: float = Field(2.0, ge=0)
    # overrides applied to every point, before the point's own
    set: tuple[str, ...] = ()
    grid: dict[str, tuple[Value, ...]] = {}
    lists: dict[str, tuple[Value, ...]] = {}
    random: RandomDraws | None = None
    # sim.seed values, each run for every parameter combination
    seeds: tuple[int, ...] = (0,)
    maps: tuple[MapSpec, ...] = ()
    bands: tuple[BandSpec, ...] = ()
    search: SearchSpec | None = None

    @model_validator(mode="after")
    def _consistent(self) -> SweepSpec:
        lengths = {len(v) for v in self.lists.values()}
        if len(lengths) > 1:
            raise ValueError(f"lists must have equal lengths, got {sorted(lengths)}")
        paths = [*self.grid, *self.lists, *(self.random.params if self.random else {})]
        if len(paths) != len(set(paths)):
            raise ValueError("a parameter path appears in more than one of grid, lists, random")
        if any(not v for v in self.grid.values()):
            raise ValueError("every grid parameter needs at least one value")
        return self

    @property
    def parameters(self) -> list[str]:
        return [*self.grid, *self.lists, *(self.random.params if self.random else {})]

    def combinations(self) -> list[dict[str, Value]]:
        """Every parameter combination (without seeds), in a fixed order."""
        grid = [dict(zip(self.grid, values)) for values in itertools.product(*self.grid.values())]
        lists = [dict(zip(self.lists, values)) for values in zip(*self.lists.values())] or [{}]
        draws: list[dict[str, Value]] = [{}]
        if self.random is not None:
            rng = np.random.default_rng(self.random.seed)
            draws = [{p: d.sample(rng) for p, d in self.random.params.items()} for _ in range(self.random.n)]
        return [{**g, **li, **d} for g in grid for li in lists for d in draws]

    def overrides(self, params: dict[str, Value], seed: int) -> tuple[str, ...]:
        """The point's ``--set`` list: the spec's, its parameters (as JSON, which YAML reads), seed, duration."""
        own = [f"{path}={json.dumps(value)}" for path, value in params.items()]
        duration = [f"deployment.duration_s={self.duration_s!r}"] if self.duration_s is not None else []
        return (*self.set, *own, f"sim.seed={seed}", *duration)


def load_spec(path: Path) -> SweepSpec:
    """The spec at ``path``; a relative profile path is taken relative to the spec's folder."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise CampaignError(f"{path}: cannot read the sweep spec: {exc}") from None
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise CampaignError(f"{path}: {exc}") from None
    profile = Path(spec.profile)
    if spec.profile.endswith((".yaml", ".yml")) and not profile.is_absolute():
        spec = spec.model_copy(update={"profile": str(path.parent / profile)})
    return spec


def cell(value: Value) -> Any:
    """A parameter value as a table cell: numbers, strings and booleans as they are, others as JSON."""
    return value if isinstance(value, (int, float, str, bool)) or value is None else json.dumps(value)
