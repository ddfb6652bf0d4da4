"""Campaign tests run real lock-step deployments; each test gets its own state folder."""

from __future__ import annotations

from pathlib import Path

import pytest

EXAMPLE_SWEEP = Path(__file__).resolve().parents[2] / "configs" / "sweeps" / "example.yaml"


@pytest.fixture(autouse=True)
def private_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Workers (spawned or Dask) inherit the environment: their status files stay in the test's folder."""
    state = tmp_path / "state"
    monkeypatch.setenv("HILCTL_STATE_DIR", str(state))
    return state
