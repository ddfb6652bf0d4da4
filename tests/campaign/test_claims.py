"""Claim verdicts: each can pass and fail, conventions are judged each, ill-posed and invalid runs get none."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hilctl.analysis.truth import with_truth
from hilctl.campaign.cases import Claims
from hilctl.campaign.claims import evaluate
from hilctl.campaign.points import Point, measurement_invalid, run_point
from hilctl.recorder.reader import read_log

READINGS = ("sampled", "zoh", "continuous")


def _claims(**extra: Any) -> Claims:
    claim = {
        "id": "c",
        "source": "Fig. 0",
        "claim": "error small",
        "check": {"runs": ["a/x"], "metric": "max_abs_error_rad", "window": "all", "relation": "<=", "bound": 0.1},
        **extra,
    }
    return Claims.model_validate({"claims": [claim]})


def _metrics(values: dict[str, dict[str, float]], **summary: Any) -> dict[str, Any]:
    return {
        run: {
            r: {"summary": dict(summary), "windows": {"all": {"max_abs_error_rad": [v, v / 2]}}} for r, v in per.items()
        }
        for run, per in values.items()
    }


def test_a_claim_passes_and_fails_on_its_own_reading_with_the_ratio_shown() -> None:
    ok = evaluate(_claims(), _metrics({"a/x": {"sampled": 0.5, "zoh": 0.05, "continuous": 0.05}}), READINGS)[0]
    assert ok.verdict == "reproduced" and ok.reading == "continuous"
    assert ok.ratio == pytest.approx(10.0)  # the sampled reading is 10x off: the report says so
    bad = evaluate(_claims(), _metrics({"a/x": {"sampled": 0.05, "zoh": 0.05, "continuous": 0.2}}), READINGS)[0]
    assert bad.verdict == "refuted" and bad.ratio == pytest.approx(4.0)


def test_each_convention_gets_its_own_verdict() -> None:
    claims = _claims(conventions={"w subtracted": {"a/x": "a/y"}})
    metrics = _metrics({"a/x": {"continuous": 0.05}, "a/y": {"continuous": 0.3}})
    r = evaluate(claims, metrics, READINGS)[0]
    assert r.verdict == "reproduced"
    assert r.conventions["w subtracted"].verdict == "refuted"
    assert r.conventions["w subtracted"].ours["continuous"] == 0.3


def test_ill_posed_and_invalid_runs_get_no_verdict() -> None:
    metrics = _metrics({"a/x": {"continuous": 0.05}})
    r = evaluate(_claims(ill_posed="infeasible case"), metrics, READINGS)[0]
    assert r.verdict == "ill-posed" and r.note == "infeasible case" and r.ours["continuous"] == 0.05
    stuck = _metrics({"a/x": {"continuous": 0.05}}, measurement_valid=False, measurement_invalid_reason="EMCY 0x7300")
    r = evaluate(_claims(), stuck, READINGS)[0]
    assert r.verdict == "invalid" and "0x7300" in r.note
    absent = _metrics({"a/x": {"sampled": 0.05}})
    assert evaluate(_claims(), absent, READINGS)[0].verdict == "n/a"


def test_a_run_whose_sensor_stuck_or_faulted_is_flagged_invalid(tmp_path: Path) -> None:
    """A real lock-step run, then its measured q held (a saturated encoder) or a 0x7300 drive fault."""
    result = run_point(Point("valid", "sim-nominal", ("deployment.duration_s=0.3",)), str(tmp_path))
    assert result.summary["measurement_valid"] is True
    log = with_truth(read_log(Path(result.summary["log"])))
    assert measurement_invalid(log, 0.0) is None
    log.cycles["q"][100:, 1] = log.cycles["q"][100, 1]  # the elbow's reading stops moving
    why = measurement_invalid(log, 0.0)
    assert why is not None and "departs from the truth" in why
    log.events.append({"kind": "fault", "check": "drive_fault", "code": "0x7300", "t_s": 0.2})
    why = measurement_invalid(log, 0.0)
    assert why is not None and "0x7300" in why
    log.events[-1] = {"kind": "fault", "check": "drive_fault", "detail": "node 2 reported sensor", "t_s": 0.2}
    why = measurement_invalid(log, 0.0)
    assert why is not None and "reported sensor" in why
    assert np.isfinite(log.cycles["q_true"]).all()


def test_log_none_keeps_the_metrics_and_no_mcap(tmp_path: Path) -> None:
    point = Point("metrics-only", "sim-nominal", ("deployment.duration_s=0.2",), keep_series=True)
    r = run_point(replace(point, log="none"), str(tmp_path))
    assert r.summary["log"] is None and not list(tmp_path.glob("*.mcap"))
    assert r.summary["cycles"] == 200 and r.series is not None and len(r.series.t_s) == 200
