"""The writer's message appender writes, byte for byte, the file mcap's own ``add_message`` writes."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from hilctl.recorder.appender import MessageAppender


def _file(use_appender: bool, *, chunk_size: int = 4096, use_chunking: bool = True) -> tuple[bytes, bool]:
    """Three channels, messages of varied sizes, times out of order and repeated, many chunks."""
    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD, use_chunking=use_chunking)
    w.start(profile="ros2", library="test")
    schema = w.register_schema("s", SchemaEncoding.ROS2, b"float64 x\n")
    channels = [w.register_channel(f"/t{i}", MessageEncoding.CDR, schema) for i in range(3)]
    appender = MessageAppender(w)
    rng = np.random.default_rng(5)
    t = 1_700_000_000_000_000_000
    for k in range(3000):
        t += int(rng.integers(-2_000, 1_000_000))  # mostly forward, now and then back
        ch = channels[int(rng.integers(3))]
        data = rng.bytes(int(rng.integers(0, 300)))
        if use_appender:
            appender.add(ch, t, data, t + 7, k & 0xFFFFFFFF)
        else:
            w.add_message(ch, log_time=t, data=data, publish_time=t + 7, sequence=k & 0xFFFFFFFF)
        if k % 1000 == 999:
            w.flush()  # type: ignore[no-untyped-call]  # a chunk closed early, as the flush interval does
    w.finish()  # type: ignore[no-untyped-call]
    return out.getvalue(), appender.fast


@pytest.mark.parametrize("chunk_size", [1024, 64 * 1024])
def test_appended_file_is_the_librarys_byte_for_byte(chunk_size: int) -> None:
    mine, fast = _file(True, chunk_size=chunk_size)
    theirs, _ = _file(False, chunk_size=chunk_size)
    assert fast  # the path under test ran, not the fallback
    assert mine == theirs
    summary = make_reader(io.BytesIO(mine)).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 3000 and summary.statistics.chunk_count > 3


def test_a_writer_without_chunks_goes_through_the_library() -> None:
    mine, fast = _file(True, use_chunking=False)
    assert not fast
    assert mine == _file(False, use_chunking=False)[0]
