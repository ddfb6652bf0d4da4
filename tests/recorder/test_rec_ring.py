"""The shared-memory ring: order, wrap-around, drop-and-count when full, cross-process, cleanup."""

from __future__ import annotations

import multiprocessing
from multiprocessing import shared_memory

import numpy as np
import pytest

from hilctl.recorder.record import cycle_dtype, record_buffer
from hilctl.recorder.ring import ShmRing
from tests.recorder.helpers import ring_consumer


def test_full_ring_drops_and_counts_without_blocking() -> None:
    with ShmRing.create(cycle_dtype(2), 8) as ring:
        buf = record_buffer(2)
        results = []
        for i in range(20):
            buf["cycle"] = i
            results.append(ring.push(buf))
        assert results == [True] * 8 + [False] * 12
        assert ring.dropped == 12 and ring.pushed == 8 and len(ring) == 8
        assert ring.pop_many(100)["cycle"].tolist() == list(range(8))
        buf["cycle"] = 99
        assert ring.push(buf)  # space again after the consumer popped


def test_wraps_around_in_order() -> None:
    with ShmRing.create(cycle_dtype(1), 5) as ring:
        buf = record_buffer(1)
        seen: list[int] = []
        for i in range(37):
            buf["cycle"], buf["q"] = i, [i * 0.5]
            assert ring.push(buf)
            if i % 3 == 2:
                got = ring.pop_many(4)
                seen += got["cycle"].tolist()
                assert (got["q"][:, 0] == got["cycle"] * 0.5).all()
        seen += ring.pop_many(1000)["cycle"].tolist()
        assert seen == list(range(37)) and ring.dropped == 0


def test_cross_process_consumer_sees_every_record() -> None:
    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    with ShmRing.create(cycle_dtype(2), 64) as ring:
        proc = ctx.Process(target=ring_consumer, args=(ring.name, 3000, q))
        proc.start()
        buf = record_buffer(2)
        i = 0
        while i < 3000 and proc.is_alive():  # retries on full only here; the recorder never does
            buf["cycle"] = i
            if ring.push(buf):
                i += 1
        got = q.get(timeout=30)
        proc.join(30)
    assert got == list(range(3000)) and proc.exitcode == 0


def test_attach_rejects_wrong_record_size_and_unlink_removes_block() -> None:
    ring = ShmRing.create(cycle_dtype(2), 4)
    name = ring.name
    with pytest.raises(ValueError, match="not a ring"):
        ShmRing.attach(name, cycle_dtype(3))
    ring.close()
    ring.unlink()
    ring.unlink()  # idempotent
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=name)


def test_capacity_validated() -> None:
    with pytest.raises(ValueError, match="capacity"):
        ShmRing.create(np.dtype("<f8"), 1)
