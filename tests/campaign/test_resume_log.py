"""A resume honours ``--log``: a point finished without a log runs again when the mode asks for
one; a point whose log is there is reused."""

from __future__ import annotations

import json
from pathlib import Path

from hilctl.campaign.points import Point, is_done
from hilctl.campaign.sweep import run_sweep
from hilctl.campaign.sweep_spec import SweepSpec

SPEC = {"name": "r", "profile": "sim-nominal", "duration_s": 0.3, "settle_s": 0.1, "grid": {"controller.alpha": [8]}}


def test_a_sweep_resumed_with_a_log_runs_the_points_finished_without_one(tmp_path: Path) -> None:
    spec = SweepSpec.model_validate(SPEC)
    first = run_sweep(spec, tmp_path, jobs=1, log="none")
    assert (first.ran, first.reused) == (1, 0) and not list(tmp_path.glob("*.mcap"))
    again = run_sweep(spec, tmp_path, jobs=1, log="full")
    assert (again.ran, again.reused) == (1, 0)
    assert len(list(tmp_path.glob("*.mcap"))) == 1 and again.rows[0]["log"].endswith(".mcap")
    third = run_sweep(spec, tmp_path, jobs=1, log="full")
    assert (third.ran, third.reused) == (0, 1)
    assert run_sweep(spec, tmp_path, jobs=1, log="none").ran == 0  # a log nobody asked for is no reason to rerun


def test_a_reproduce_record_naming_a_missing_log_is_not_done(tmp_path: Path) -> None:
    record = tmp_path / "points" / "p.json"
    record.parent.mkdir()
    record.write_text(json.dumps({"log": str(tmp_path / "p.mcap")}))
    sampled = Point("p", "sim-nominal", log="full")
    assert not is_done(sampled, tmp_path, record)
    (tmp_path / "p.mcap").write_bytes(b"")
    assert is_done(sampled, tmp_path, record)
    record.write_text(json.dumps({"log": None}))
    assert not is_done(sampled, tmp_path, record) and is_done(Point("p", "sim-nominal", log="none"), tmp_path, record)
    assert is_done(Point("p", "sim-nominal", reading="continuous", log="full"), tmp_path, record)  # writes no log
