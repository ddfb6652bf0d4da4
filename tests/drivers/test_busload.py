"""Worst-case bus load: what fits classic CAN at 1 Mbit/s and what needs CAN FD."""

from __future__ import annotations

import pytest

from hilctl_drivers.busload import bus_load, bus_load_breakdown, classic_frame_bits, fd_length


def test_classic_frame_bits_worst_case() -> None:
    assert classic_frame_bits(8) == 135
    assert classic_frame_bits(1) == 65
    assert classic_frame_bits(0) == 55
    with pytest.raises(ValueError, match="0..8"):
        classic_frame_bits(9)


def test_design_figures() -> None:
    assert bus_load(2, 1000) == pytest.approx(0.636, abs=0.005)  # DESIGN: about 62 %; protocol 3 adds POSITION
    assert bus_load(7, 1000) > 1.0  # 7 joints do not fit classic CAN at 1 kHz
    assert bus_load(7, 100) < 0.5
    assert bus_load(7, 1000, fd=True) < 0.7  # one broadcast command frame + FD data phase
    assert bus_load(7, 1000, fd=True, data_bitrate=2_000_000) > 1.0  # but not at a 2 Mbit/s data phase


def test_breakdown_sums_and_scales() -> None:
    rows = bus_load_breakdown(2, 1000)
    assert [r.name for r in rows] == ["SYNC", "COMMAND", "FEEDBACK", "STATUS", "POSITION", "HEARTBEAT"]
    assert sum(r.load for r in rows) == pytest.approx(bus_load(2, 1000))
    assert {r.name: r.frames_per_s for r in rows}["FEEDBACK"] == 2000
    assert {r.name: r.frames_per_s for r in rows}["POSITION"] == 20
    assert bus_load(2, 500) < bus_load(2, 1000) < bus_load(3, 1000)
    fd = {r.name: r for r in bus_load_breakdown(7, 1000, fd=True)}
    assert fd["COMMAND (broadcast)"].payload_bytes == 56 and fd_length(56) == 64


@pytest.mark.parametrize("args", [(0, 1000), (8, 1000), (2, 0), (2, -1.0)])
def test_bad_arguments(args: tuple[int, float]) -> None:
    with pytest.raises(ValueError):
        bus_load(*args)
