"""The base install is what a real-arm host needs: validating a profile and running a ``can`` link
import no MuJoCo, matplotlib or foxglove-sdk (the extras ``sim``, ``plot``, ``live``)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

EXTRAS_MODULES = ("mujoco", "matplotlib", "foxglove", "pyarrow", "cantools")


def _without_extras(argv: list[str]) -> subprocess.CompletedProcess[str]:
    """``hilctl argv`` in a fresh interpreter where importing an extra's module fails."""
    code = textwrap.dedent(
        f"""
        import sys
        for name in {EXTRAS_MODULES!r}:
            sys.modules[name] = None  # import raises ImportError, as when the extra is missing
        from hilctl.cli import main
        rc = main({argv!r})
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in {EXTRAS_MODULES!r} and sys.modules[m])
        print("LOADED", loaded, file=sys.stderr)
        sys.exit(rc)
        """
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_validate_real_arm_profile_without_extras() -> None:
    proc = _without_extras(["validate", "kinova-gen2"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "LOADED []" in proc.stderr


def test_run_can_link_without_extras(tmp_path: Path) -> None:
    """A real-arm profile on python-can's virtual bus: nobody answers, so the run ends in comm loss
    with the drives never seen safe (exit 5), having built the whole stack (driver, recorder, URDF,
    summary) without an extra."""
    argv = ["run", "kinova-gen2", "--duration", "0.3", "--json", "--out", str(tmp_path)]
    proc = _without_extras([*argv, "--set", "link.bus.interface=virtual"])
    assert proc.returncode == 5, proc.stderr[-2000:]
    assert "ImportError" not in proc.stderr and "ModuleNotFoundError" not in proc.stderr
    assert "LOADED []" in proc.stderr
