"""The whole stack in simulated time: CAN codec, virtual arm, driver, watchdogs, recorder, analysis."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from tests.daemon.conftest import SUMMARY_KEYS, hilctl, summary_of


@pytest.mark.slow
def test_lockstep_nominal_20s_through_the_whole_stack(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl("run", "sim-nominal", "--lockstep", "--json", "--out", str(tmp_path), env=hil_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = summary_of(proc)
    assert s.keys() >= SUMMARY_KEYS
    assert s["cycles"] == 20000
    assert s["records_dropped"] == 0 and s["recovered"] is False
    assert s["torque_limit_nm"] == 40
    assert max(s["max_abs_torque_nm"]) <= 40.0
    assert all(r < 0.01 for r in s["steady_rmse_rad"]), s["steady_rmse_rad"]
    assert set(s["loop"]) >= {"lateness_p50_s", "lateness_p99_s", "lateness_max_s", "overruns"}
    assert s["faults"] == []

    # the standard ros2 decoder reads what analysis read in bulk
    log = Path(s["log"])
    with log.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        taus, cycles = [], []
        for _, _, msg, dec in reader.iter_decoded_messages(topics=["/hil/cycle"]):
            taus.append(dec.tau_applied)
            cycles.append(msg.sequence)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = [a.name for a in reader.iter_attachments()]
    assert len(cycles) == 20000 and cycles == list(range(20000))
    assert np.abs(np.array(taus)).max() <= 40.0
    assert meta["hilctl"]["profile_name"] == "sim-nominal"
    assert any(name.endswith(".yaml") for name in attachments)

    # analyze on the file gives the same numbers as the run
    again = summary_of(hilctl("analyze", str(log), "--json", env=hil_env))
    assert again["cycles"] == s["cycles"]
    assert again["steady_rmse_rad"] == s["steady_rmse_rad"]
