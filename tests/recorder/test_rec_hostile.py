"""Hostile logs: decompression bombs, FIFOs, flipped bits, zero cycles. Refused fast (exit 1) or
read as far as the bytes allow, saying what was lost."""

from __future__ import annotations

import json
import os
import random
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from hilctl.cli import main
from hilctl.exit_codes import EXIT_INPUT, EXIT_OK
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
from hilctl.recorder.reader import MAX_CHUNK_BYTES, read_log
from tests.recorder.helpers import chunk_record, hostile_logs, random_records

MAGIC = b"\x89MCAP0\r\n"
META = {"rate_hz": "1000", "period_s": "0.001", "torque_limit_nm": "40", "joints": '["j1","j2"]'}


def _record(folder: Path, name: str, count: int) -> Path:
    rec = Recorder(
        folder, name, 2, metadata=META, profile_yaml="p: 1\n", options=RecorderOptions(chunk_size_bytes=4096)
    )
    with rec:
        for r in random_records(2, count, seed=7):
            rec.record(r)
    (path,) = rec.finish().paths
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("hostile")
    return {"full": _record(tmp, "full", 2000), "zero": _record(tmp, "zero", 0)}


def _analyze(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, object] | None, str]:
    rc = main(["analyze", str(path), "--json"])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, (json.loads(out) if rc == EXIT_OK else None), err


@pytest.mark.parametrize(
    "declared, payload",
    [
        (2**40, 64 * 1024),  # a 64 KiB chunk that claims a terabyte
        (64 * 1024 * 1024, 64 * 1024 * 1024),  # honest size, ratio of ~30000
    ],
)
def test_decompression_bomb_is_refused_fast(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], declared: int, payload: int
) -> None:
    path = tmp_path / "bomb.mcap"
    path.write_bytes(MAGIC + chunk_record(bytes(payload), declared))
    t0 = time.perf_counter()
    rc, _, err = _analyze(path, capsys)
    assert rc == EXIT_INPUT and "decompression bomb" in err and str(path) in err
    assert time.perf_counter() - t0 < 2.0
    assert MAX_CHUNK_BYTES < 2**40


def test_chunk_inflating_beyond_its_declared_size_is_damage(tmp_path: Path, logs: dict[str, Path]) -> None:
    good = logs["full"].read_bytes()
    path = tmp_path / "liar.mcap"
    path.write_bytes(good[:8] + chunk_record(bytes(1 << 20), 1024) + good[8:])
    log = read_log(path)
    assert log.damaged_records == 1 and len(log.cycles) == 2000


def test_fifo_is_refused_not_waited_on(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "run.mcap"
    os.mkfifo(fifo)
    rc, _, err = _analyze(fifo, capsys)
    assert rc == EXIT_INPUT and "not a regular file" in err


def test_not_an_mcap_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"hello, world" * 10)
    rc, _, err = _analyze(path, capsys)
    assert rc == EXIT_INPUT and "not an MCAP file" in err


def test_zero_cycle_log_summarises(logs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    rc, s, _ = _analyze(logs["zero"], capsys)
    assert rc == EXIT_OK and s is not None
    assert s["cycles"] == 0 and s["recovered"] is False and s["rmse_rad"] == [None, None]


def test_one_flipped_bit_loses_one_chunk_not_the_rest(tmp_path: Path, logs: dict[str, Path]) -> None:
    """Before: every chunk after the flip was dropped (median 868 of 2000 cycles kept here)."""
    data = logs["full"].read_bytes()
    kept, lost = [], []
    for seed in range(12):
        rng = random.Random(seed)
        flipped = bytearray(data)
        pos = rng.randrange(len(flipped) // 10, len(flipped) * 9 // 10)  # inside the data section
        flipped[pos] ^= 1 << rng.randrange(8)
        path = tmp_path / f"flip{seed}.mcap"
        path.write_bytes(flipped)
        log = read_log(path)
        kept.append(len(log.cycles))
        if len(log.cycles) < 2000:
            assert log.recovered and log.truncated_reason is not None and "damaged" in log.truncated_reason
            assert log.cycles_lost == 2000 - len(log.cycles)
            lost.append(log.cycles_lost)
    assert float(np.median(kept)) >= 1950, kept
    assert min(kept) >= 1900, kept  # one 4 KiB chunk holds about 13 cycles


def test_broken_length_field_resynchronises(tmp_path: Path, logs: dict[str, Path]) -> None:
    data = bytearray(logs["full"].read_bytes())
    starts = [
        i for i in range(8, len(data) // 2) if data[i] == 0x06 and struct.unpack_from("<Q", data, i + 1)[0] < 10_000
    ][:3]
    pos = starts[-1]
    data[pos + 8] ^= 0x40  # the length's top byte: the framing itself is broken
    cut = bytes(data[: len(data) - 200])  # and no summary to lean on
    path = tmp_path / "resync.mcap"
    path.write_bytes(cut)
    log = read_log(path)
    assert log.recovered and log.damaged_records >= 1
    assert len(log.cycles) >= 1900, len(log.cycles)


#: a bound that says "finished", not "fast": the reader's work on a 1 MB file is capped (16x
#: inflation, size/8 records, a linear resync); bench/bench_recorder.py --hostile measures it
HOSTILE_BOUND_S = 60.0


def test_any_hostile_megabyte_finishes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Before: a 623 KB log ran for more than 120 s; 20 MB of one byte value took 96 s to resync."""
    for name, path in hostile_logs(tmp_path).items():
        t0 = time.perf_counter()
        rc, _, err = _analyze(path, capsys)
        took = time.perf_counter() - t0
        assert rc in (EXIT_OK, EXIT_INPUT), (name, err)
        assert took < HOSTILE_BOUND_S, f"{name}: {took:.1f} s"


def test_many_chunks_cannot_add_up_to_a_bomb(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = hostile_logs(tmp_path, size=4 << 20)["many-bombs"]
    rc, _, err = _analyze(path, capsys)
    assert rc == EXIT_INPUT and "inflate to more than 16x the file" in err


def test_a_default_log_loses_at_most_5_percent_to_a_flipped_bit(tmp_path: Path) -> None:
    """Default options (64 KiB chunks, 0.1 s flush): one chunk is about 68 cycles of 2 joints."""
    rec = Recorder(tmp_path, "default", 2, metadata=META, profile_yaml="p: 1\n")
    with rec:
        for r in random_records(2, 2000, seed=3):
            rec.record(r)
    (path,) = rec.finish().paths
    data = path.read_bytes()
    for seed in range(8):
        rng = random.Random(seed)
        flipped = bytearray(data)
        pos = rng.randrange(len(flipped) // 10, len(flipped) * 9 // 10)
        flipped[pos] ^= 1 << rng.randrange(8)
        bad = tmp_path / f"flip{seed}.mcap"
        bad.write_bytes(flipped)
        assert len(read_log(bad).cycles) >= 1900, seed
