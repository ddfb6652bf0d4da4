"""Fuzzed inputs through the real CLI entry point: mutated profiles, ``--set`` overrides, damaged logs.

Each example must end with exit 0 or 1 (never 4 = a bug, never an uncaught exception), and a
refusal must name the file it refused. Seeded (``derandomize``) with a fixed example budget, so a
run is repeatable and bounded (about 20 s on a loaded 2-core machine).
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hilctl.cli import main
from hilctl.config.loader import resolve
from hilctl.exit_codes import EXIT_INPUT, EXIT_OK
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
from tests.recorder.helpers import random_records

FUZZ = settings(
    max_examples=40,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
BASE_LINES = resolve("sim-nominal")[0].read_text().splitlines(keepends=True)
FIELDS = [
    "deployment.rate_hz",
    "deployment.duration_s",
    "deployment.name",
    "deployment.clock",
    "arm.joints.0.torque_limit_nm",
    "arm.joints.1.position_min_rad",
    "arm.joints",
    "arm.model.l1_m",
    "trajectory.amplitude_rad",
    "trajectory.omega_rad_s.1",
    "driver.bus.interface",
    "driver.bus.zenoh.connect",
    "driver.feedback_timeout_cycles",
    "controller.l",
    "controller.kind",
    "controller.K1",
    "controller.n_neurons",
    "controller.substeps",
    "filter.enabled",
    "watchdogs.torque_bound.policy",
    "recorder.chunk_size_bytes",
    "recorder.out_dir",
    "realtime.cpu_affinity",
    "sim.q0_rad",
    "sim.faults.frames",
    "sim.disturbance",
    "nosuch.key",
]
VALUES = st.one_of(
    st.sampled_from(
        [
            "off",
            "on",
            "yes",
            "no",
            "null",
            "~",
            ".inf",
            "-.inf",
            ".nan",
            "1e300",
            "-1e300",
            "0",
            "-1",
            "[]",
            "{}",
            "[1, 2]",
            "[.inf, 0]",
            "&a [*a]",
            "*x",
            "'",
            "[[[[[[",
            "tcp/0x0:1",
            "0x10",
            "1_000",
            "2026-01-01",
            "!!binary aGk=",
            "!!python/object:os.system {}",
            "{kind: pid}",
            "[{node: 9}]",
            "\u00e9",
            "\x00",
            "a: b: c",
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.text(max_size=30),
)


@pytest.fixture(scope="module")
def workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        yield Path(tmp)


def _check(rc: int, err: str, named: str) -> None:
    assert rc in (EXIT_OK, EXIT_INPUT), f"exit {rc}: {err[-800:]}"
    assert "Traceback" not in err
    if rc == EXIT_INPUT:
        assert named in err, err[-800:]


@st.composite
def mutated_profile(draw: st.DrawFn) -> bytes:
    lines = list(BASE_LINES)
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["value", "delete", "duplicate", "indent", "insert", "truncate", "bytes"]))
        if op == "value" and ":" in lines[i]:
            key = lines[i].split(":", 1)[0]
            lines[i] = f"{key}: {draw(VALUES)}\n"
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "indent":
            lines[i] = "  " + lines[i]
        elif op == "insert":
            lines.insert(i, draw(st.text(max_size=40)) + "\n")
        elif op == "truncate":
            lines = lines[:i]
        if not lines:
            lines = [""]
    data = "".join(lines).encode("utf-8", "surrogatepass")
    if draw(st.booleans()):  # a raw byte here and there: non-UTF-8 files too
        pos = draw(st.integers(0, max(0, len(data) - 1)))
        data = data[:pos] + bytes([draw(st.integers(0, 255))]) + data[pos + 1 :]
    return data


@FUZZ
@given(text=mutated_profile())
def test_mutated_profiles_exit_0_or_1_naming_the_file(
    text: bytes, workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = workdir / "fuzzed.yaml"
    path.write_bytes(text)
    rc = main(["validate", str(path)])
    _check(rc, capsys.readouterr().err, str(path))


@FUZZ
@given(overrides=st.lists(st.tuples(st.sampled_from(FIELDS), VALUES), min_size=1, max_size=3))
def test_set_overrides_exit_0_or_1_naming_the_file(
    overrides: list[tuple[str, str]], capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["validate", "sim-nominal"]
    for key, value in overrides:
        args += ["--set", f"{key}={value}"]
    rc = main(args)
    _check(rc, capsys.readouterr().err, "sim-nominal.yaml")


@pytest.fixture(scope="module")
def small_log(workdir: Path) -> bytes:
    rec = Recorder(
        workdir,
        "small",
        2,
        metadata={"rate_hz": "1000", "joints": '["a","b"]'},
        profile_yaml="p: 1\n",
        options=RecorderOptions(chunk_size_bytes=4096),
    )
    with rec:
        for i, r in enumerate(random_records(2, 300, seed=11)):
            rec.record(r)
            if i % 100 == 0:
                rec.event("info", t_ns=int(r["t_ns"]), cycle=i, note="x")
    (path,) = rec.finish().paths
    return path.read_bytes()


@st.composite
def damaged_log(draw: st.DrawFn, original: bytes) -> bytes:
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "byte", "truncate", "zero_run"]))
        if not data:
            break
        pos = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[pos] ^= 1 << draw(st.integers(0, 7))
        elif op == "byte":
            data[pos] = draw(st.integers(0, 255))
        elif op == "truncate":
            del data[pos:]
        else:
            data[pos : pos + 64] = bytes(len(data[pos : pos + 64]))
    return bytes(data)


@FUZZ
@given(seed_data=st.data())
def test_damaged_logs_exit_0_or_1_naming_the_file(
    seed_data: st.DataObject, small_log: bytes, workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = workdir / "fuzzed.mcap"
    path.write_bytes(seed_data.draw(damaged_log(small_log)))
    rc = main(["analyze", str(path), "--json"])
    out, err = capsys.readouterr()
    _check(rc, err, str(path))
    if rc == EXIT_OK:
        summary = json.loads(out)
        assert 0 <= summary["cycles"] <= 300
