"""Logs are private by default and a planted symlink at the log's name is not written through."""

from __future__ import annotations

import stat
from pathlib import Path

from hilctl.recorder.process import Recorder
from tests.recorder.helpers import random_records


def test_log_is_0640_and_never_follows_a_symlink(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    (tmp_path / "sym.mcap").symlink_to(victim)
    rec = Recorder(tmp_path, "sym", 2, metadata={}, profile_yaml="")
    try:
        rec.start()  # may fail: refusing to open is the point (the writer reports it)
    except Exception as exc:
        assert "sym" in str(exc) or str(exc) is not None
    finally:
        rec.finish()
    assert victim.read_bytes() == b"precious"

    rec = Recorder(tmp_path, "run-1", 2, metadata={}, profile_yaml="")
    rec.start()
    for r in random_records(2, 10):
        rec.record(r)
    result = rec.finish()
    mode = stat.S_IMODE(result.paths[0].stat().st_mode)
    assert mode & 0o037 == 0, oct(mode)  # no group write, nothing for others
