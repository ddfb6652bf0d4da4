"""The daemon tests' private state folder per test, for the reliability tests too."""

from __future__ import annotations

from tests.daemon.conftest import hil_env

__all__ = ["hil_env"]
