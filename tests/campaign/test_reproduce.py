"""``hilctl reproduce`` end to end on short runs: every claim gets a verdict, every figure is drawn."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from hilctl.campaign.cases import load_cases, load_claims


def test_reproduce_writes_metrics_figures_and_a_verdict_per_claim(tmp_path: Path) -> None:
    out = tmp_path / "repro"
    proc = subprocess.run(
        [sys.executable, "-m", "hilctl", "reproduce", "--out", str(out), "--duration", "0.6", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout)
    cases = load_cases()
    ids = [c.id for c in load_claims(cases).claims]
    assert [c["id"] for c in result["claims"]] == ids
    verdicts = {"reproduced", "refuted", "ill-posed", "invalid", "n/a", "not rerunnable"}
    assert {c["verdict"] for c in result["claims"]} <= verdicts
    assert all(c["reading"] in ("sampled", "zoh", "continuous") for c in result["claims"] if c["relation"])
    assert result["ran"] > 0 and result["reused"] == 0

    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["runs"]) == set(cases.run_keys())
    x0 = metrics["runs"]["nominal/proposed-x0"]
    readings = ("sampled", "zoh", "continuous")
    for reading in readings:
        assert x0[reading]["summary"]["exit_code"] == 0  # the observer-at-zero case runs to its end
        assert x0[reading]["summary"]["measurement_valid"] is True
        assert list(x0[reading]["windows"]) == ["0-0.5", "0.5-2", "all", "conditions"]
    # no saturation: the transient the paper's text does not show (SPEC item 14) is applied in full
    peak = {r: max(x0[r]["windows"]["0-0.5"]["max_abs_torque_applied_nm"]) for r in readings}
    assert peak["sampled"] > 80.0
    assert abs(peak["sampled"] - peak["continuous"]) < 0.05 * peak["continuous"]
    # the PID has no continuous reading: not run there, its claims rest on the sampled one
    assert "continuous" not in metrics["runs"]["experiment/pid"]

    figures = (
        "fig02_error",
        "fig03_nn_norm",
        "fig04_torque",
        "fig07_torque",
        "fig09-10_error",
        "fig13_velocity_error",
        "nominal_cost",
    )
    for name in figures:
        assert (out / f"{name}.png").stat().st_size > 10_000
    assert not list(out.glob("*.mcap"))  # the default --log none: the figures read the kept series
    report = (out / "report.md").read_text()
    assert "**refuted**" in report and "**ill-posed**" in report
    assert "w subtracted (eq. 4)" in report and "X-hat1(0) = q(0)" in report
    assert "zero-order hold" in report and "continuous" in report and "sampled" in report

    # a rerun of the same settings resumes: nothing runs again, the verdicts are the same
    again = subprocess.run(
        [sys.executable, "-m", "hilctl", "reproduce", "--out", str(out), "--duration", "0.6", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert again.returncode == 0, again.stderr[-3000:]
    resumed = json.loads(again.stdout)
    assert resumed["ran"] == 0 and resumed["reused"] == result["ran"]
    assert [c["verdict"] for c in resumed["claims"]] == [c["verdict"] for c in result["claims"]]
