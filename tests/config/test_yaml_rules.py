"""Inputs that passed the schema and then crashed or hung: each is refused early with exit 1 and a
``FILE: field.path: reason`` (or ``FILE: line N ...``) line, never a traceback."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from hilctl.cli import main
from hilctl.config import load_profile
from hilctl.config.loader import resolve
from hilctl.config.strict_yaml import MAX_ALIASES, MAX_DEPTH
from hilctl.exceptions import ProfileError
from hilctl.exit_codes import EXIT_INPUT, EXIT_OK

BASE = resolve("sim-nominal")[0].read_text()


def _write(tmp_path: Path, text: str, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _bomb(levels: int, width: int = 9) -> str:
    text = "x-0: &a0 [" + ", ".join(["1.0"] * width) + "]\n"
    for i in range(1, levels):
        text += f"x-{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]\n"
    return text


def _validate(path: Path | str, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str]:
    rc = main(["validate", str(path), *extra])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def test_duplicate_key_names_the_key_and_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = BASE.replace("  rate_hz: 1000\n", "  rate_hz: 1000\n  rate_hz: 100\n", 1)
    rc, err = _validate(_write(tmp_path, text), capsys)
    line = text.splitlines().index("  rate_hz: 100") + 1
    assert rc == EXIT_INPUT
    assert f"p.yaml: line {line} column 3: invalid YAML: duplicate key 'rate_hz' (first at line {line - 1})" in err


def test_duplicate_key_in_a_flow_mapping(tmp_path: Path) -> None:
    text = BASE.replace("torque_limit_nm: 40,", "torque_limit_nm: 40, torque_limit_nm: 300,", 1)
    with pytest.raises(ProfileError, match="duplicate key 'torque_limit_nm'"):
        load_profile(str(_write(tmp_path, text)))


@pytest.mark.parametrize("word", ["off", "Off", "OFF"])
def test_policy_off_unquoted_is_the_policy(tmp_path: Path, word: str) -> None:
    text = BASE.replace("velocity_limit: {policy: warn}", f"velocity_limit: {{policy: {word.lower()}}}")
    assert load_profile(str(_write(tmp_path, text))).profile.watchdogs.velocity_limit.policy == "off"
    assert (
        load_profile("sim-nominal", ["watchdogs.velocity_limit.policy=off"]).profile.watchdogs.velocity_limit.policy
        == "off"
    )


@pytest.mark.parametrize(
    "word, value", [("yes", True), ("no", False), ("on", True), ("off", False), ("true", True), ("False", False)]
)
def test_bool_fields_still_read_yaml_11_words(word: str, value: bool) -> None:
    assert load_profile("sim-nominal", [f"realtime.mlockall={word}"]).profile.realtime.mlockall is value


def test_alias_bomb_is_refused_quickly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = _bomb(9) + BASE.replace("amplitude_rad: [1.0, 1.0]", "amplitude_rad: *a8")
    t0 = time.perf_counter()
    rc, err = _validate(_write(tmp_path, text), capsys)
    elapsed = time.perf_counter() - t0
    assert rc == EXIT_INPUT and "aliases are expanded (an alias bomb?)" in err and "p.yaml: line" in err
    assert elapsed < 1.0, elapsed


def test_too_many_aliases(tmp_path: Path) -> None:
    text = "x-0: &a 1.0\nx-1: [" + ", ".join(["*a"] * (MAX_ALIASES + 1)) + "]\n" + BASE
    with pytest.raises(ProfileError, match=f"more than {MAX_ALIASES} aliases"):
        load_profile(str(_write(tmp_path, text)))


def test_recursive_alias(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="alias bomb"):
        load_profile(str(_write(tmp_path, "x: &r [*r]\n" + BASE)))


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 500, 5000])
def test_deep_nesting_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str], depth: int) -> None:
    text = BASE + "extra: " + "[" * depth + "]" * depth + "\n"
    rc, err = _validate(_write(tmp_path, text), capsys)
    assert rc == EXIT_INPUT and f"nested deeper than {MAX_DEPTH} levels" in err
    rc, err = _validate("sim-nominal", capsys, "--set", "sim.q0_rad=" + "[" * depth + "]" * depth)
    assert rc == EXIT_INPUT and "--set sim.q0_rad=" in err and "nested deeper" in err


def test_non_utf8_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes(BASE.replace("Default.", "D\u00e9fault.").encode("latin-1"))
    rc, err = _validate(path, capsys)
    assert rc == EXIT_INPUT and f"{path}: line 2: not UTF-8 text (byte 0xe9" in err


def test_a_fifo_profile_is_not_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import os

    fifo = tmp_path / "p.yaml"
    os.mkfifo(fifo)
    rc, _ = _validate(fifo, capsys)
    assert rc == EXIT_INPUT


@pytest.mark.parametrize(
    "override, field",
    [
        ("controller.l=1e300", "controller.l: magnitude above"),
        ("controller.l=1.0e300", "controller.l: magnitude above"),
        ("controller.gamma=.inf", "controller.gamma: must be a finite number"),
        ("controller.b_f=.nan", "controller.b_f: "),
        ("controller.n_neurons=100000000", "controller.n_neurons: must be at most 10000"),
        ("trajectory.amplitude_rad=[.inf, 1.0]", "trajectory.amplitude_rad.0: Input should be a finite number"),
        ("trajectory.offset_rad.1=-.inf", "trajectory.offset_rad.1: Input should be a finite number"),
        ("trajectory.omega_rad_s=[.nan, 1]", "trajectory.omega_rad_s.0: Input should be a finite number"),
        ("watchdogs.torque_slew.torque_slew_nm_per_s=.inf", "watchdogs.torque_slew.torque_slew_nm_per_s: "),
        ("watchdogs.torque_slew.torque_slew_nm_per_s=1e12", "watchdogs.torque_slew.torque_slew_nm_per_s: "),
        ("sim.q0_rad=[1e300, 0]", "sim.q0_rad.0: Input should be less than or equal to 1000000"),
        (
            "sim.disturbance={kind: gaussian, mean_nm: 0, variance_nm2: 1, start_s: .inf}",
            "sim.disturbance.start_s: Input should be a finite number",
        ),
        ("recorder.finish_timeout_s=.inf", "recorder.finish_timeout_s: Input should be a finite number"),
        ("sim.faults.outliers=[{node: 1, rate: 0.5, magnitude_rad: 1e300}]", "sim.faults.outliers.0.magnitude_rad: "),
        ("deployment.duration_s=.inf", "deployment.duration_s: "),
    ],
)
def test_non_finite_and_huge_numbers_name_the_field(
    override: str, field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, err = _validate("sim-nominal", capsys, "--set", override)
    assert rc == EXIT_INPUT
    assert f"sim-nominal.yaml: {field}" in err, err


def test_shipped_profiles_still_pass(capsys: pytest.CaptureFixture[str]) -> None:
    rc, err = _validate("sim-nominal", capsys)
    assert rc == EXIT_OK, err
