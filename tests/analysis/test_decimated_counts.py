"""A decimated log's summary counts every cycle of the run: watchdog firings, overruns and cycles
come from the decimation record, not from the one cycle in ten the log kept."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hilctl.analysis.summary import summarize
from hilctl.recorder.decimate import decimate_log
from hilctl.recorder.reader import read_log
from tests.recorder.helpers import record_run


def test_summary_of_a_decimated_log_counts_the_dropped_cycles(tmp_path: Path) -> None:
    path, recs = record_run(tmp_path, count=1000, can=False)  # random flags and overruns every cycle
    full = summarize(read_log(path))
    assert full["cycles"] == 1000 and full["loop"]["overruns"] == int(np.count_nonzero(recs["overrun"]))
    assert full["watchdog"]["torque_slew"] == int(np.count_nonzero(recs["watchdog_flags"] & 2))
    kept = recs[recs["cycle"] % 10 == 0]
    assert np.count_nonzero(kept["watchdog_flags"] & 2) < full["watchdog"]["torque_slew"] / 5  # most fire in dropped

    dec = summarize(read_log(decimate_log([path], 10)))
    assert dec["decimation"] == 10 and dec["cycles_kept"] == 100
    assert dec["cycles"] == full["cycles"]
    assert dec["watchdog"] == full["watchdog"]
    assert dec["loop"]["overruns"] == full["loop"]["overruns"]
