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
    assert {c["verdict"] for c in result["claims"]} <= {"reproduced", "refuted", "not rerunnable"}

    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["runs"]) == set(cases.run_keys())
    x0 = metrics["runs"]["nominal/proposed-x0"]
    for reading in ("sampled", "continuous"):
        assert x0[reading]["summary"]["exit_code"] == 0  # the observer-at-zero case runs to its end
        assert list(x0[reading]["windows"]) == ["0-0.5", "0.5-2", "all"]
    # no saturation: the transient the paper's text does not show (SPEC item 14) is applied in full
    peak = {r: max(x0[r]["windows"]["0-0.5"]["max_abs_torque_applied_nm"]) for r in ("sampled", "continuous")}
    assert peak["sampled"] > 80.0
    assert abs(peak["sampled"] - peak["continuous"]) < 0.05 * peak["continuous"]

    figures = ("fig02_error", "fig03_nn_norm", "fig04_torque", "fig07_torque", "fig09-10_error", "fig13_velocity_error")
    for name in figures:
        assert (out / f"{name}.png").stat().st_size > 10_000
    assert (out / "nominal.proposed-x0.sampled.mcap").is_file()
    report = (out / "report.md").read_text()
    assert "| **refuted** |" in report or "| **reproduced** |" in report
    assert "continuous" in report and "sampled" in report
