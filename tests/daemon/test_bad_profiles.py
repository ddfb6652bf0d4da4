"""Bad profiles: exit 1, the field named, no traceback, nothing started."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.daemon.conftest import hilctl

CASES = {
    "unknown key": (["--set", "deployment.speed=3"], "deployment.speed"),
    "wrong type": (["--set", "deployment.rate_hz=fast"], "deployment.rate_hz"),
    "infeasible gains": (["--set", "controller.l=5000", "--set", "controller.substeps=1"], "controller"),
    "bus cannot carry the rate": (["--set", "deployment.rate_hz=5000", "--set", "sim.timestep_s=0.0002"], "bus load"),
    "rate not whole physics steps": (["--set", "deployment.rate_hz=2000"], "deployment.rate_hz"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_validate_rejects_with_the_field_named(case: str, hil_env: dict[str, str]) -> None:
    args, field = CASES[case]
    proc = hilctl("validate", "sim-nominal", *args, env=hil_env)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    out = proc.stdout + proc.stderr
    assert field in out
    assert "Traceback" not in out


def test_run_refuses_a_bad_profile_before_touching_anything(tmp_path: Path, hil_env: dict[str, str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("description: x\ndeployment: {name: x, rate_hz: 1000, duration_s: 1, colour: red}\n")
    proc = hilctl("run", str(bad), "--out", str(tmp_path / "logs"), env=hil_env)
    assert proc.returncode == 1
    assert "bad.yaml" in proc.stderr and "deployment.colour" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_every_shipped_profile_validates(hil_env: dict[str, str]) -> None:
    names = [line.split()[0] for line in hilctl("profiles", env=hil_env).stdout.splitlines()]
    assert {
        "sim-nominal",
        "sim-uncertain",
        "sim-uncertain-mass",
        "sim-robust",
        "sim-pid",
        "sim-pid-100hz",
        "kinova-gen2",
    } <= set(names)
    proc = hilctl("validate", *names, env=hil_env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
