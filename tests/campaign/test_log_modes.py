"""``--log decimated``: a smaller MCAP that the log tools read as any log, metrics from every cycle."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from hilctl.analysis.info import format_info, log_info
from hilctl.analysis.summary import summarize
from hilctl.campaign.log_modes import DECIMATED_RATE_HZ, decimation_factor, log_mode
from hilctl.campaign.points import Point, run_point
from hilctl.recorder.decimate import META_DECIMATION, decimate_log
from hilctl.recorder.reader import read_log
from tests.recorder.helpers import record_run


def test_a_decimated_log_keeps_one_cycle_in_ten_and_says_so(tmp_path: Path) -> None:
    base = Point("p", "sim-nominal", ("deployment.duration_s=0.5",))
    full = run_point(replace(base, key="full"), str(tmp_path))
    dec = run_point(replace(base, key="dec", log="decimated"), str(tmp_path))
    for metric in ("cycles", "rmse_rad", "max_abs_error_rad", "max_abs_torque_nm", "duration_s"):
        assert dec.summary[metric] == full.summary[metric], metric  # taken before decimating
    path = Path(dec.summary["log"])
    assert path.name == "dec.mcap" and dec.summary["log_decimation"] == 10
    assert path.stat().st_size < Path(full.summary["log"]).stat().st_size / 3
    log = read_log(path)
    assert len(log.cycles) == 50 and (log.cycles["cycle"] % 10 == 0).all()
    assert log.metadata[META_DECIMATION]["cycles_recorded"] == "500"
    assert [e["kind"] for e in log.events] == [e["kind"] for e in read_log(Path(full.summary["log"])).events]
    s = summarize(log)
    assert s["decimation"] == 10 and s["records_dropped"] == 0 and s["duration_s"] == pytest.approx(0.5)
    info = log_info(path)
    assert info["cycles"] == 50 and info["duration_s"] == pytest.approx(0.5) and info["exit"]["clean"]
    assert "1 cycle in 10 kept" in "\n".join(format_info(info))
    assert not list(tmp_path.glob("*.decimating"))


def test_a_segmented_run_decimates_to_one_listed_file(tmp_path: Path) -> None:
    point = Point("seg", "sim-nominal", ("deployment.duration_s=0.5", "recorder.segment_max_s=0.2"), log="decimated")
    summary = run_point(point, str(tmp_path)).summary
    assert summary["segments"] == [summary["log"]] and Path(summary["log"]).is_file()
    assert sorted(p.name for p in tmp_path.glob("*.mcap*")) == [Path(summary["log"]).name]
    assert len(read_log(Path(summary["log"])).cycles) == 50


def test_a_failed_decimation_leaves_the_log_and_no_temp_file(tmp_path: Path) -> None:
    path, recs = record_run(tmp_path, count=300, can=False)
    with pytest.raises(OSError):
        decimate_log([path, tmp_path / "run-001.mcap"], 10)  # the second segment is missing
    assert not list(tmp_path.glob("*.decimating"))
    assert len(read_log(path).cycles) == len(recs)  # the full log, untouched


def test_an_unknown_log_mode_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="--log must be one of full, decimated, none"):
        log_mode("half")


@pytest.mark.parametrize(("rate_hz", "every"), [(1000, 10), (500, 5), (250, 2), (199, 1), (150, 1), (100, 1), (50, 1)])
def test_decimation_never_keeps_less_than_the_decimated_rate(rate_hz: float, every: int) -> None:
    assert decimation_factor(rate_hz) == every and rate_hz / every >= min(rate_hz, DECIMATED_RATE_HZ)
