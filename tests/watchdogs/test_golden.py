"""The registered checks give, bit for bit, the verdicts the hand-written ``Watchdogs.check`` gave
before them: torque, flags, trip and messages of every cycle of the scripted fault scenario.

A deliberate change of a verdict is re-recorded with
``python -m tests.watchdogs.scenario > tests/watchdogs/golden_verdicts.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilctl.config.profile import WatchdogsConfig
from hilctl.watchdogs import Watchdogs
from tests.watchdogs import scenario

GOLDEN = json.loads((Path(__file__).parent / "golden_verdicts.json").read_text())


def _make(cfg: WatchdogsConfig) -> Watchdogs:
    return Watchdogs(cfg, scenario.JOINTS, scenario.PERIOD_S)


@pytest.mark.parametrize("policies", sorted(scenario.POLICIES))
def test_verdicts_match_the_recorded_trace(policies: str) -> None:
    got = scenario.digest(scenario.trace(_make, policies))
    want = GOLDEN[policies]
    assert got["fired"] == want["fired"]
    assert got["trips"] == want["trips"]
    assert got["sha256"] == want["sha256"]


def test_the_scenario_reaches_every_check_and_policy() -> None:
    fired = {key for digest in GOLDEN.values() for key in digest["fired"]}
    assert fired == set(WatchdogsConfig.model_fields)
    assert len(GOLDEN["trip"]["trips"]) > 50 and GOLDEN["clamp"]["trips"]  # non_finite trips under clamp
