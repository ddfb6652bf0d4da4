"""Open a python-can bus by interface name, with one typed error for "cannot have this bus".

Interfaces come from python-can's own lazy table plus the ``can.interface`` entry points
(this project registers ``zenoh``), so ``socketcan`` (a real arm), ``socketcand``, ``virtual``
and ``zenoh`` all go through this same call.
"""

from __future__ import annotations

from typing import Any

import can

from hilctl.exceptions import DriverNotAvailableError


def open_bus(interface: str, channel: str, **kwargs: Any) -> can.BusABC:
    """``can.Bus(interface=..., channel=..., **kwargs)``; not installed / cannot open -> DriverNotAvailableError."""
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (NotImplementedError, ImportError) as e:  # unknown interface or its module fails to import
        raise DriverNotAvailableError(f"CAN interface {interface!r} is not available: {e}") from None
    except (can.CanError, OSError) as e:  # the interface exists but the channel cannot be opened
        raise DriverNotAvailableError(f"cannot open CAN interface {interface!r} channel {channel!r}: {e}") from None


def send_all(bus: can.BusABC, msgs: list[can.Message]) -> None:
    """Send one cycle's frames; a bus with ``send_batch`` (the Zenoh bus) gets them in one write."""
    batch = getattr(bus, "send_batch", None)
    if batch is not None:
        batch(msgs)
    else:
        for m in msgs:
            bus.send(m)
