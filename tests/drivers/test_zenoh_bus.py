"""The Zenoh python-can bus on loopback: frames both ways between roles, no echo, batches, timed waits, shutdown."""

from __future__ import annotations

import time
from collections.abc import Iterator

import can
import pytest

from hilctl.exceptions import DriverNotAvailableError
from hilctl_drivers.bus import open_bus
from hilctl_drivers.zenoh_bus import ZenohBus, bus_key, pack_frames, unpack_frames


def _wait_linked(a: can.BusABC, b: can.BusABC) -> None:
    """Zenoh links asynchronously: ping until a frame gets through (bounded)."""
    for _ in range(100):
        b.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
        if a.recv(0.05) is not None:
            while a.recv(0.05) is not None:
                pass
            return
    raise AssertionError("zenoh peers never linked")


@pytest.fixture
def pair(endpoint: str) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    a = can.Bus(interface="zenoh", channel="t", listen=[endpoint], role="drives")  # through the entry point
    b = open_bus("zenoh", "t", connect=[endpoint])  # role host by default
    try:
        _wait_linked(a, b)
        yield a, b
    finally:
        a.shutdown()
        b.shutdown()


def test_entry_point_gives_a_zenoh_bus(pair: tuple[can.BusABC, can.BusABC]) -> None:
    assert all(isinstance(x, ZenohBus) for x in pair)


def test_frames_both_ways_in_order_without_echo(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    sent = [can.Message(arbitration_id=0x200 + i, data=bytes([i] * 8), is_extended_id=False) for i in range(1, 8)]
    for m in sent:
        a.send(m)
    got = [b.recv(2.0) for _ in sent]
    assert [(m.arbitration_id, bytes(m.data)) for m in got if m] == [(m.arbitration_id, bytes(m.data)) for m in sent]
    assert a.recv(0.1) is None  # own frames are not echoed
    b.send(can.Message(arbitration_id=0x12345, data=b"\x01\x02", is_extended_id=True))
    back = a.recv(2.0)
    assert back is not None and back.is_extended_id and back.arbitration_id == 0x12345
    assert bytes(back.data) == b"\x01\x02" and back.channel == "t"


def test_batch_is_one_sample_and_keeps_every_frame(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    batch = [can.Message(arbitration_id=0x181 + i, data=bytes(8), is_extended_id=False) for i in range(3)]
    assert isinstance(a, ZenohBus)
    a.send_batch(batch)
    assert [b.recv(2.0).arbitration_id for _ in batch] == [0x181, 0x182, 0x183]  # type: ignore[union-attr]


def test_keys_split_by_direction() -> None:
    assert bus_key("hil0", "host") == "hilctl/can/hil0/host"
    assert bus_key("hil0", "drives") == "hilctl/can/hil0/drives"
    with pytest.raises(ValueError, match="role"):
        ZenohBus("t", listen=["tcp/127.0.0.1:1"], role="monitor")  # type: ignore[arg-type]


def test_a_role_does_not_hear_its_own_role(endpoint: str) -> None:
    """Two hosts on one bus: a command reaches the drives, never the other host."""
    drives = ZenohBus("t", listen=[endpoint], role="drives")
    h1, h2 = ZenohBus("t", connect=[endpoint]), ZenohBus("t", connect=[endpoint])
    try:
        _wait_linked(drives, h1)
        _wait_linked(drives, h2)
        h1.send(can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False))
        assert drives.recv(2.0) is not None
        assert h2.recv(0.2) is None
    finally:
        for x in (drives, h1, h2):
            x.shutdown()


def test_timed_wait_ends_at_its_deadline(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, _ = pair
    for timeout in (0.0, 0.005, 0.05):
        t0 = time.monotonic()
        assert a.recv(timeout) is None
        assert timeout <= time.monotonic() - t0 < timeout + 0.05


def test_other_channel_is_not_heard(endpoint: str) -> None:
    a = ZenohBus("x", listen=[endpoint], role="drives")
    b = ZenohBus("y", connect=[endpoint])
    c = ZenohBus("x", connect=[endpoint])
    try:
        _wait_linked(a, c)
        c.send(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))
        assert a.recv(2.0) is not None
        assert b.recv(0.2) is None
    finally:
        for x in (a, b, c):
            x.shutdown()


def test_wire_format_round_trip_and_truncation() -> None:
    msgs = [
        can.Message(arbitration_id=0x201, data=b"\x01\x02\x03", is_extended_id=False),
        can.Message(arbitration_id=0x80, data=b"", is_extended_id=False),
    ]
    payload = pack_frames(msgs)
    back = unpack_frames(payload, "c", 1.0)
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(0x201, b"\x01\x02\x03"), (0x80, b"")]
    assert len(unpack_frames(payload[:7], "c", 1.0)) == 0  # a cut frame is dropped, never half-applied


def test_shutdown_is_idempotent_and_send_after_fails(endpoint: str) -> None:
    bus = ZenohBus("t", listen=[endpoint])
    bus.shutdown()
    bus.shutdown()
    with pytest.raises(can.CanOperationError):
        bus.send(can.Message(arbitration_id=0x80, data=b"\x00", is_extended_id=False))


def test_open_bus_maps_unavailable_buses() -> None:
    with pytest.raises(DriverNotAvailableError, match="not available"):
        open_bus("no-such-interface", "x")
    with pytest.raises(DriverNotAvailableError, match="cannot open"):
        open_bus("zenoh", "x")  # no endpoints
    with pytest.raises(DriverNotAvailableError):
        open_bus("socketcan", "hilctl-no-such-can")  # this kernel has no CAN; a real arm uses can0


def test_zenoh_endpoint_in_use_is_reported(endpoint: str) -> None:
    a = ZenohBus("t", listen=[endpoint])
    try:
        with pytest.raises(DriverNotAvailableError):
            open_bus("zenoh", "t", listen=[endpoint])
    finally:
        a.shutdown()
