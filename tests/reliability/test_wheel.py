"""The wheel the image installs, in a fresh venv: the base install validates a real-arm profile
(and has no MuJoCo), the ``sim`` extra on top runs a lock-step deployment."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
STEP_TIMEOUT_S = 900  # a cold pip cache downloads numpy, scipy, numba, mujoco


def _run(*argv: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [str(a) for a in argv], capture_output=True, text=True, timeout=STEP_TIMEOUT_S, cwd=cwd, check=False
    )
    assert proc.returncode == 0, f"{argv}: {proc.stderr[-3000:]}"
    return proc


@pytest.mark.slow
def test_wheel_in_fresh_venv(tmp_path: Path) -> None:
    dist, venv = tmp_path / "dist", tmp_path / "venv"
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "--wheel-dir", dist, ROOT)
    (wheel,) = dist.glob("hilctl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "hilctl/configs/kinova-gen2.yaml" in names and "hilctl_drivers/protocol.dbc" in names
    assert not [n for n in names if n.startswith(("tests/", "drivers/", "sim/"))]
    folders = {
        "hilctl": "hilctl",
        "drivers/hilctl_drivers": "hilctl_drivers",
        "sim/hilctl_sim": "hilctl_sim",
        "configs": "hilctl/configs",
    }
    for src, installed in folders.items():  # every package of the source tree is in the wheel
        for init in (ROOT / src).rglob("__init__.py"):
            inside = init.relative_to(ROOT / src).as_posix()
            assert f"{installed}/{inside}" in names, inside

    _run(sys.executable, "-m", "venv", venv)
    pip, python, hilctl = venv / "bin" / "pip", venv / "bin" / "python", venv / "bin" / "hilctl"
    _run(pip, "install", "-q", wheel)
    _run(hilctl, "validate", "kinova-gen2", cwd=tmp_path)
    missing = subprocess.run([python, "-c", "import mujoco"], capture_output=True, check=False)
    assert missing.returncode != 0, "the base install must not pull in MuJoCo"

    _run(pip, "install", "-q", f"hilctl[sim] @ {wheel.as_uri()}")
    proc = _run(hilctl, "run", "--lockstep", "--duration", "0.5", "--json", "--out", tmp_path / "logs", cwd=tmp_path)
    summary = json.loads(proc.stdout)
    assert summary["cycles"] == 500 and summary["records_dropped"] == 0
