"""Make ``tests.recorder.helpers`` importable here too (and in spawned children)."""

from __future__ import annotations

import sys
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:
    sys.path.append(_ROOT)

from tests.daemon.conftest import hil_env  # noqa: E402 - the daemon tests' private state folder per test

__all__ = ["hil_env"]
