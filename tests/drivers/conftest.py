"""Fixtures of the driver tests: a fresh loopback endpoint per test and the hardware flag.

Tests marked ``hardware`` need a real CAN interface and run only with ``HILCTL_HARDWARE=1``
(``HILCTL_CAN_CHANNEL`` names it, default ``can0``).
"""

from __future__ import annotations

import os

import pytest

from hilctl_drivers.zenoh_bus import free_loopback_endpoint

HARDWARE = os.environ.get("HILCTL_HARDWARE") == "1"


@pytest.fixture
def endpoint() -> str:
    return free_loopback_endpoint()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if HARDWARE:
        return
    skip = pytest.mark.skip(reason="needs a real CAN interface: set HILCTL_HARDWARE=1")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
