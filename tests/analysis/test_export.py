"""hilctl export: tables with named columns, CAN logs that python-can replays and reads back."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from hilctl.analysis.export import export
from hilctl.cli import main
from hilctl.exceptions import ExportError
from hilctl.exit_codes import EXIT_INPUT, EXIT_OK
from tests.recorder.helpers import record_run

N = 300


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    return record_run(tmp_path_factory.mktemp("export"), N)


def test_csv_header_names_units_and_values(log_path: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, recs = log_path
    out = export(path, "csv", out=tmp_path / "c.csv")
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[:3] == ["t_ns", "cycle", "t_s"]
    for name in (
        "q_shoulder_rad",
        "q_elbow_rad",
        "tau_cmd_elbow_nm",
        "xhat2_shoulder_rad_s",
        "qdot_true_elbow_rad_s",
        "drive_state_elbow",
        "watchdog_flags",
    ):
        assert name in header
    assert len(rows) == N + 1
    col = [float(r[header.index("q_shoulder_rad")]) for r in rows[1:]]
    np.testing.assert_array_equal(col, recs["q"][:, 0])
    assert [int(r[0]) for r in rows[1:]] == recs["t_ns"].tolist()


def test_parquet_named_columns_and_rows(log_path: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    path, recs = log_path
    df = pd.read_parquet(export(path, "parquet", out=tmp_path / "c.parquet"))
    assert len(df) == N
    np.testing.assert_array_equal(df["tau_cmd_elbow_nm"].to_numpy(), recs["tau_cmd"][:, 1])
    assert df["t_ns"].dtype == np.int64
    events = pd.read_parquet(export(path, "parquet", out=tmp_path / "e.parquet", topics=["/rosout"]))
    assert events["kind"].tolist() == ["watchdog"] * 3


def test_parquet_without_pyarrow_names_the_extra(
    log_path: tuple[Path, np.ndarray], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    with pytest.raises(ExportError, match=r"hilctl\[export\]"):
        export(log_path[0], "parquet", out=tmp_path / "c.parquet")


def test_candump_replays_with_can_player(log_path: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    out = tmp_path / "frames.log"
    assert main(["export", str(log_path[0]), "--format", "candump", "--out", str(out)]) == EXIT_OK
    proc = subprocess.run(
        [sys.executable, "-m", "can.player", "-i", "virtual", "-c", "x", "--ignore-timestamps", "-v", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    printed = [line for line in proc.stdout.splitlines() if "ID:" in line]
    assert len(printed) == N + 3


@pytest.mark.parametrize("fmt", ["asc", "blf"])
def test_asc_and_blf_read_back(log_path: tuple[Path, np.ndarray], tmp_path: Path, fmt: str) -> None:
    path, recs = log_path
    only_classic = export(path, fmt, out=tmp_path / f"c.{fmt}", topics=["/hil/can"])
    msgs = list(can.LogReader(only_classic))
    assert len(msgs) == N and not any(m.is_fd for m in msgs)
    assert msgs[5].arbitration_id == 0x181 and bytes(msgs[5].data) == bytes([5, 1, 2])
    assert [m.is_rx for m in msgs[:4]] == [True, False, True, False]
    gaps = np.diff([m.timestamp for m in msgs])  # ASC reads back relative to its start
    np.testing.assert_allclose(gaps, np.diff(recs["t_ns"]) / 1e9, atol=2e-6)
    fd = [m for m in can.LogReader(export(path, fmt, out=tmp_path / f"a.{fmt}")) if m.is_fd]
    assert len(fd) == 3 and bytes(fd[0].data) == bytes(range(12)) and fd[0].is_extended_id


def test_can_formats_need_a_can_channel(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = record_run(tmp_path, 20, can=False)
    assert main(["export", str(path), "--format", "blf"]) == EXIT_INPUT
    assert "recorder.can: true" in capsys.readouterr().err
    with pytest.raises(ExportError, match="one topic"):
        export(path, "csv", topics=["/hil/cycle", "/rosout"])
