"""read_log: clean files, truncated files, a SIGKILLed control process, rotated segments."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from hilctl.exceptions import RecorderError
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
from hilctl.recorder.reader import read_log, resolve_segments
from tests.recorder.helpers import random_records


def _record(tmp_path: Path, name: str, recs: np.ndarray, **opts: object) -> list[Path]:
    rec = Recorder(
        tmp_path, name, 2, metadata={"rate_hz": "1000"}, profile_yaml="p: 1\n", options=RecorderOptions(**opts)
    )  # type: ignore[arg-type]
    with rec:
        for i, r in enumerate(recs):
            rec.record(r)
            if i % 500 == 0:
                rec.event("info", t_ns=int(r["t_ns"]), cycle=i, note=f"at {i}")
    return rec.finish().paths


@pytest.fixture(scope="module")
def chunky(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """A 3000-record log in many small chunks."""
    tmp = tmp_path_factory.mktemp("chunky")
    recs = random_records(2, 3000, seed=3)
    (path,) = _record(tmp, "chunky", recs, chunk_size_bytes=8192)
    return path, recs


def test_clean_file_reads_indexed(chunky: tuple[Path, np.ndarray]) -> None:
    path, recs = chunky
    log = read_log(path)
    assert not log.recovered and log.truncated_reason is None
    assert log.cycles.dtype == recs.dtype and len(log.cycles) == 3000
    for name in recs.dtype.names or ():
        np.testing.assert_array_equal(log.cycles[name], recs[name], err_msg=name)
    assert [e["cycle"] for e in log.events] == [0, 500, 1000, 1500, 2000, 2500]
    assert log.metadata["hilctl"]["rate_hz"] == "1000" and log.metadata["hilctl.result"]["clean"] == "true"
    assert log.attachments == {"profile.yaml": b"p: 1\n"} and log.n_joints == 2


@pytest.mark.parametrize("fraction", [0.3, 0.77, 0.999])
def test_truncated_file_recovers_every_complete_chunk(
    chunky: tuple[Path, np.ndarray], tmp_path: Path, fraction: float
) -> None:
    path, recs = chunky
    data = path.read_bytes()
    cut = int(len(data) * fraction)
    expected = 0  # cycle messages in the chunks that end before the cut, counted by the mcap library
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and len(summary.chunk_indexes) > 10
        cycle_ch = next(c.id for c in summary.channels.values() if c.topic == "/hil/cycle")
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length <= cut:
                f.seek(ci.chunk_start_offset + 9)
                records = breakup_chunk(Chunk.read(ReadDataStream(f)))
                expected += sum(isinstance(r, Message) and r.channel_id == cycle_ch for r in records)
    short = tmp_path / "cut.mcap"
    short.write_bytes(data[:cut])
    log = read_log(short)
    assert log.recovered and log.truncated_reason is not None and "recovered" in log.truncated_reason
    assert len(log.cycles) == expected > 0
    np.testing.assert_array_equal(log.cycles["q"], recs["q"][:expected])
    assert log.metadata["hilctl"]["deployment_id"] == "chunky"
    if fraction < 0.9:
        assert "hilctl.result" not in log.metadata  # the final counts were in the lost tail


def test_file_cut_inside_header_is_an_error(chunky: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, _ = chunky
    short = tmp_path / "stub.mcap"
    short.write_bytes(path.read_bytes()[:40])
    with pytest.raises(RecorderError, match="no readable /hil/cycle"):
        read_log(short)
    with pytest.raises(RecorderError, match="not found"):
        read_log(tmp_path / "missing.mcap")


_CONTROL = """
import sys, time
from pathlib import Path
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
if __name__ == "__main__":
    rec = Recorder(Path(sys.argv[1]), "killed", 2, metadata={}, profile_yaml="",
                   options=RecorderOptions(flush_interval_s=0.2))
    rec.start()
    buf = rec.record_buffer()
    i = 0
    while True:
        buf["cycle"], buf["t_ns"], buf["q"] = i, rec.clock.now_ns(), [i, -i]
        rec.record(buf)
        if i == 300:
            print("running", flush=True)
        i += 1
        time.sleep(0.001)
"""


def test_sigkill_of_control_process_writer_finalises(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-c", _CONTROL, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "running"
        time.sleep(0.5)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 30
        log = None
        while time.monotonic() < deadline:
            try:
                log = read_log(tmp_path / "killed.mcap")
                if not log.recovered:
                    break
            except RecorderError:
                pass
            time.sleep(0.2)
    finally:
        proc.kill()
    assert log is not None and not log.recovered  # the writer noticed and wrote the index
    assert log.metadata["hilctl.result"]["reason"] == "control process died"
    n = len(log.cycles)
    assert n > 300 and log.cycles["cycle"].tolist() == list(range(n))
    assert (log.cycles["q"][:, 0] == np.arange(n)).all()


@pytest.mark.parametrize(
    "opts", [{"segment_max_s": 1.0, "flush_interval_s": 0.5}, {"segment_max_bytes": 65536, "chunk_size_bytes": 16384}]
)
def test_rotation_into_segments_reads_back_as_one_run(tmp_path: Path, opts: dict[str, float]) -> None:
    recs = random_records(2, 3500, seed=5)  # 3.5 s of log time at 1 kHz
    paths = _record(tmp_path, "long", recs, **opts)
    assert len(paths) >= 3 and paths[0].name == "long-001.mcap" and not (tmp_path / "long.mcap").exists()
    assert resolve_segments(paths[1]) == paths == resolve_segments(tmp_path / "long.mcap")
    if "segment_max_s" in opts:
        assert len(paths) == 4
    log = read_log(paths[-1])
    assert not log.recovered and log.paths == paths
    np.testing.assert_array_equal(log.cycles["tau_cmd"], recs["tau_cmd"])
    assert log.metadata["hilctl"]["segment"] == str(len(paths))
    assert log.metadata["hilctl.result"]["segments"] == str(len(paths))
    assert len(log.events) == 7
