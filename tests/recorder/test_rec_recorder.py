"""Recorder -> writer process -> MCAP file, read back with the mcap library's standard readers."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pydantic
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hilctl.exceptions import RecorderError
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
from hilctl.recorder.record import cycle_layout
from tests.recorder.helpers import random_records

META = {
    "rate_hz": "1000",
    "period_s": "0.001",
    "torque_limit_nm": "40",
    "joints": '["j1","j2"]',
    "controller": "eso-rbf",
    "profile_name": "sim-nominal",
}


def test_round_trip_with_events_can_metadata_attachment(tmp_path: Path) -> None:
    recs = random_records(2, 3000)
    rec = Recorder(
        tmp_path,
        "run-1",
        2,
        metadata=META,
        profile_yaml="deployment:\n  rate_hz: 1000\n",
        options=RecorderOptions(can=True),
    )
    rec.start()
    for i, r in enumerate(recs):
        assert rec.record(r)
        if i % 1000 == 0:
            assert rec.event("state", t_ns=int(r["t_ns"]), cycle=i, state="run", value=float("nan"))
        rec.can_frame(int(r["t_ns"]), 0x181, bytes([i % 256, 1, 2]))
    rec.event("fault", check="torque_bound", tau=np.array([1.0, np.inf]))
    result = rec.finish()
    assert rec.finish() is result  # idempotent
    assert result.paths == [tmp_path / "run-1.mcap"]
    assert (result.records_written, result.records_dropped) == (3000, 0)
    assert (result.events_written, result.can_frames_written) == (4, 3000)

    layout = cycle_layout(2)
    with open(result.paths[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        payloads, seqs, times = [], [], []
        for _, _channel, msg in reader.iter_messages(topics=["/hil/cycle"]):
            payloads.append(msg.data)
            seqs.append(msg.sequence)
            times.append(msg.log_time)
        back = layout.decode_many(b"".join(payloads), len(payloads))
        assert seqs == list(range(3000)) and times == recs["t_ns"].tolist()
        for name in recs.dtype.names or ():
            np.testing.assert_array_equal(back[name], recs[name], err_msg=name)
        decoded = [d for _, _, _, d in reader.iter_decoded_messages(topics=["/hil/cycle"])]
        assert len(decoded) == 3000 and decoded[1234].q == recs["q"][1234].tolist()
        logs = [d for _, _, _, d in reader.iter_decoded_messages(topics=["/rosout"])]
        assert [(lg.level, lg.name) for lg in logs[-2:]] == [(20, "hilctl.state"), (40, "hilctl.fault")]
        events = [json.loads(lg.msg) for lg in logs]
        assert [e["kind"] for e in events] == ["state"] * 3 + ["fault"]
        assert events[0]["value"] is None and events[-1]["tau"] == [1.0, None]
        assert events[-1]["cycle"] == 2999  # defaults to the last recorded cycle
        frames = [d for _, _, _, d in reader.iter_decoded_messages(topics=["/hil/can"])]
        assert len(frames) == 3000 and frames[5].data[:3] == bytes([5, 1, 2])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["hilctl"]["deployment_id"] == "run-1" and meta["hilctl"]["rate_hz"] == "1000"
        assert {"version", "hostname", "platform", "python"} <= meta["hilctl"].keys()
        assert meta["hilctl.result"]["clean"] == "true"
        assert meta["hilctl.result"]["records_written"] == "3000"
        atts = list(reader.iter_attachments())
        assert [a.name for a in atts] == ["profile.yaml"] and b"rate_hz: 1000" in atts[0].data


def test_small_ring_drops_and_counts(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, "tiny", 2, metadata={}, profile_yaml="", options=RecorderOptions(ring_capacity=16))
    rec.start()
    recs = random_records(2, 5000)
    accepted = sum(rec.record(r) for r in recs)  # far faster than the writer's 2 ms polling
    result = rec.finish()
    assert result.records_dropped == 5000 - accepted > 0
    assert result.records_written == accepted


def test_contract_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="deployment_id"):
        Recorder(tmp_path, "../evil", 2, metadata={}, profile_yaml="")
    with pytest.raises(TypeError, match="rate_hz"):
        Recorder(tmp_path, "x", 2, metadata={"rate_hz": 1000}, profile_yaml="")  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="reserved"):
        Recorder(tmp_path, "x", 2, metadata={"version": "9"}, profile_yaml="")
    with pytest.raises(pydantic.ValidationError, match="bogus"):
        RecorderOptions(bogus=1)  # type: ignore[call-arg]
    with pytest.raises(pydantic.ValidationError, match="segment_max_s"):
        RecorderOptions(segment_max_s=0.5, flush_interval_s=1.0)
    with pytest.raises(pydantic.ValidationError, match="chunk_size_bytes"):
        RecorderOptions(segment_max_bytes=100_000, chunk_size_bytes=200_000)
    rec = Recorder(tmp_path, "x", 2, metadata={}, profile_yaml="")
    with pytest.raises(RecorderError, match="before start"):
        rec.record(random_records(2, 1)[0])
    assert rec.finish().paths == []  # finish without start is a no-op
    rec2 = Recorder(tmp_path, "y", 2, metadata={}, profile_yaml="")
    with rec2:
        with pytest.raises(ValueError, match="kind"):
            rec2.event("bogus")
        assert rec2.can_frame(0, 1, b"") is False  # CAN recording off
    assert rec2.finish().paths == [tmp_path / "y.mcap"]


def test_a_fault_event_is_on_disk_before_the_time_flush(tmp_path: Path) -> None:
    """A fault or state event is flushed as soon as the writer takes it, whatever flush_interval_s."""
    from hilctl.recorder.reader import read_log

    rec = Recorder(tmp_path, "urgent", 2, metadata={}, profile_yaml="", options=RecorderOptions(flush_interval_s=10.0))
    rec.start()
    try:
        buf = rec.record_buffer()
        for i in range(50):
            buf["cycle"], buf["t_ns"] = i, rec.clock.now_ns()
            rec.record(buf)
        rec.event("fault", cause="test")
        deadline = time.monotonic() + 30
        events: list[dict[str, object]] = []
        while not events and time.monotonic() < deadline:
            time.sleep(0.05)
            events = [e for e in read_log(rec.log_path).events if e["kind"] == "fault"]
        assert events and events[0]["cause"] == "test"
        assert len(read_log(rec.log_path).cycles) == 50  # the cycles before it went with it
    finally:
        rec.finish()
