"""summarize() on synthetic records with known answers; write_plots() on a real recorded file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hilctl.analysis.plots import write_plots
from hilctl.analysis.summary import summarize
from hilctl.checks import Check
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
from hilctl.recorder.reader import RunLog, read_log
from hilctl.recorder.record import cycle_dtype
from tests.daemon.conftest import SUMMARY_KEYS

N = 5000  # 5 s at 1 kHz


def _synthetic() -> np.ndarray:
    c = np.zeros(N, cycle_dtype(2))
    c["cycle"] = np.arange(N)
    c["t_s"] = np.arange(N) * 1e-3
    c["t_ns"] = 1_700_000_000_000_000_000 + np.arange(N) * 1_000_000
    c["e"][:, 0] = 0.1
    c["e"][:, 1] = np.where(c["t_s"] < 2.0, 0.5, -0.01)
    c["tau_cmd"][:, 0] = np.linspace(-50, 50, N)
    c["tau_applied"] = np.clip(c["tau_cmd"], -40, 40)
    c["qdot_true"] = 1.0
    c["xhat"][:, 1] = 1.2  # joint 1 velocity estimate off by 0.2
    c["xhat"][:, 4] = 0.7  # joint 2 off by -0.3
    c["lateness_s"] = np.arange(N) % 100 * 1e-6  # 0..99 us
    c["overrun"][[10, 20, 30]] = 1
    c["watchdog_flags"][:100] = int(Check.TORQUE_BOUND)
    c["watchdog_flags"][[10, 20, 30]] |= int(Check.OVERRUN)
    c["nn_norm"] = np.linspace(0, 3, N)
    return c


def _log(cycles: np.ndarray, **meta: str) -> RunLog:
    run = {
        "rate_hz": "1000",
        "period_s": "0.001",
        "torque_limit_nm": "40",
        "joints": '["shoulder","elbow"]',
        "controller": "eso-rbf",
        "profile_name": "sim-nominal",
        "deployment_id": "d1",
    }
    fault = {"t_ns": 1, "cycle": 4000, "kind": "fault", "check": "torque_bound"}
    return RunLog(
        [Path("logs/d1.mcap")],
        cycles,
        [{"kind": "state", "t_ns": 0, "cycle": 0}, fault],
        {"hilctl": run, **({"hilctl.result": meta} if meta else {})},
        {},
    )


def test_summary_known_values_and_json_ready() -> None:
    s = summarize(_log(_synthetic()), settle_s=2.0)
    assert s.keys() >= SUMMARY_KEYS
    assert s["cycles"] == N and s["duration_s"] == pytest.approx(5.0) and s["rate_hz"] == 1000
    assert s["joints"] == ["shoulder", "elbow"] and s["torque_limit_nm"] == 40
    assert s["rmse_rad"][0] == pytest.approx(0.1)
    assert s["rmse_rad"][1] == pytest.approx(np.sqrt((2000 * 0.25 + 3000 * 1e-4) / N))
    assert s["steady_rmse_rad"] == pytest.approx([0.1, 0.01])
    assert s["max_abs_error_rad"] == pytest.approx([0.1, 0.5])
    assert s["max_abs_torque_nm"] == pytest.approx([50.0, 0.0])
    assert s["max_abs_applied_torque_nm"] == pytest.approx([40.0, 0.0])
    assert s["time_at_limit_s"][0] == pytest.approx(1.0, abs=0.01)  # |tau| >= 40 on 20 % of 5 s
    assert s["watchdog"]["torque_bound"] == 100 and s["watchdog"]["overrun"] == 3
    assert set(s["watchdog"]) == {c.key for c in Check} and s["watchdog"]["non_finite"] == 0
    assert s["loop"]["overruns"] == 3 and s["loop"]["lateness_max_s"] == pytest.approx(99e-6)
    assert s["loop"]["lateness_p50_s"] == pytest.approx(49.5e-6, abs=1e-6)
    assert [f["check"] for f in s["faults"]] == ["torque_bound"]
    assert s["velocity_error_rmse_rad_s"] == pytest.approx([0.2, 0.3])
    assert s["nn_norm_final"] == pytest.approx(3.0)
    assert s["records_dropped"] == 0 and s["recovered"] is False
    json.dumps(s, allow_nan=False)  # strict JSON: no NaN anywhere


def test_dropped_from_gaps_and_recorder_count_nan_becomes_null() -> None:
    c = _synthetic()
    c["qdot_true"] = np.nan  # a real arm: no truth
    c["lateness_s"] = np.nan
    gappy = np.delete(c, [100, 101, 102, 4000, 4001])
    s = summarize(_log(gappy))
    assert s["records_dropped"] == 5 and s["velocity_error_rmse_rad_s"] is None
    assert s["loop"]["lateness_p99_s"] is None
    assert summarize(_log(gappy, records_dropped="9"))["records_dropped"] == 9  # + 4 after the end
    json.dumps(s, allow_nan=False)


def test_plots_from_a_recorded_file(tmp_path: Path) -> None:
    c = _synthetic()
    c["e"][:, 0] = 0.05 * np.exp(-c["t_s"]) + 1e-4
    meta = {"rate_hz": "1000", "torque_limit_nm": "40", "controller": "eso-rbf", "profile_name": "synthetic"}
    with Recorder(tmp_path, "plots", 2, metadata=meta, profile_yaml="", options=RecorderOptions()) as rec:
        for r in c:
            rec.record(r)
    log = read_log(tmp_path / "plots.mcap")
    assert summarize(log)["steady_rmse_rad"] == pytest.approx([np.sqrt(np.mean(c["e"][2000:, 0] ** 2)), 0.01])
    paths = write_plots(log, tmp_path / "fig")
    names = sorted(p.name for p in paths)
    assert names == sorted(
        ["tracking_error.png", "joint_error.png", "torque.png", "nn_norm.png", "velocity_error.png", "lateness.png"]
    )
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
