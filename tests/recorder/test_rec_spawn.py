"""``Recorder.spawn()`` / ``wait_ready()``: what is queued before the writer is ready reaches the log,
and a writer that never gets ready ends in a ``RecorderError``, not a hang."""

from __future__ import annotations

from pathlib import Path

import pytest

from hilctl.exceptions import RecorderError
from hilctl.recorder.process import Recorder
from hilctl.recorder.reader import read_log
from tests.recorder.helpers import random_records


def _recorder(tmp_path: Path, dep_id: str = "spawn") -> Recorder:
    return Recorder(tmp_path, dep_id, 2, metadata={}, profile_yaml="")


def test_queued_before_ready_reaches_the_log(tmp_path: Path) -> None:
    rec = _recorder(tmp_path)
    rec.spawn()
    assert rec.event("info", message="queued before ready")  # the writer is still starting
    assert rec.record(random_records(2, 1)[0])
    rec.wait_ready()
    result = rec.finish()
    log = read_log(result.paths[0])
    assert result.records_written == 1 and len(log.cycles) == 1
    assert any(e.get("message") == "queued before ready" for e in log.events)


def test_finish_without_wait_ready_still_writes_a_readable_log(tmp_path: Path) -> None:
    rec = _recorder(tmp_path)
    rec.spawn()
    rec.event("fault", cause="the link failed to open")
    result = rec.finish()
    assert [e["cause"] for e in read_log(result.paths[0]).events if e["kind"] == "fault"] == ["the link failed to open"]
    assert rec.finish() is result  # idempotent


def test_phase_errors(tmp_path: Path) -> None:
    rec = _recorder(tmp_path)
    with pytest.raises(RecorderError, match="before spawn"):
        rec.wait_ready()
    rec.spawn()
    with pytest.raises(RecorderError, match="twice"):
        rec.spawn()
    rec.finish()
    with pytest.raises(RecorderError, match="after finish"):
        rec.wait_ready()


def test_writer_that_cannot_open_its_file_is_a_clean_error(tmp_path: Path) -> None:
    rec = _recorder(tmp_path, "blocked")
    rec.log_path.mkdir()  # the writer's file name is taken by a folder
    rec.spawn()
    with pytest.raises(RecorderError, match="exited with code"):
        rec.wait_ready()
    assert rec.finish().paths == []
    assert not rec.alive()
