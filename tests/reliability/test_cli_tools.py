"""The CLI's rough edges, as the README promises them: one exit-code table, "did you mean",
completion of profiles and paths, missing extras, every README command line well-formed."""

from __future__ import annotations

import re
import shlex
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hilctl.cli import _parser, main
from hilctl.cli_support import subparsers
from hilctl.config.loader import shipped_names
from hilctl.exit_codes import TABLE

README = Path(__file__).resolve().parents[2] / "README.md"


def _readme_exit_table() -> list[tuple[int, str]]:
    text = README.read_text()
    section = text[text.index("Exit status:") :]
    return [(int(m.group(1)), m.group(2).strip()) for m in re.finditer(r"^\| (\d) \| (.+?) \|$", section, re.M)][
        : len(TABLE)
    ]


def test_one_exit_code_table_in_code_help_and_readme(capsys: pytest.CaptureFixture[str]) -> None:
    assert [code for code, _ in TABLE] == [0, 1, 2, 3, 4, 5]
    assert _readme_exit_table() == list(TABLE)
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for code, meaning in TABLE:
        assert f"  {code}  {meaning}" in out


def test_usage_errors_exit_2_with_a_suggestion(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["valdiate", "sim-nominal"])
    assert exc.value.code == 2 and "did you mean 'validate'?" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["run", "--lockstpe"])
    assert exc.value.code == 2 and "did you mean '--lockstep'?" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["export", "x.mcap", "--format", "cvs"])
    assert exc.value.code == 2 and "did you mean 'csv'?" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["analyze", "export", "info", "compare", "identify"])
def test_a_missing_or_foreign_log_is_bad_input(command: str, tmp_path: Path) -> None:
    extra = ["--format", "csv"] if command == "export" else []
    assert main([command, str(tmp_path / "missing.mcap"), *extra]) == 1
    text = tmp_path / "notes.mcap"
    text.write_text("not a log\n")
    assert main([command, str(text), *extra]) == 1


def test_bash_completion_offers_profiles_and_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", "bash"]) == 0
    script = tmp_path / "hilctl.bash"
    script.write_text(capsys.readouterr().out)
    (tmp_path / "mine.yaml").write_text("{}\n")
    (tmp_path / "run.mcap").write_bytes(b"")

    def complete(line: str) -> list[str]:
        words = line.split(" ")
        code = f"""
            source {shlex.quote(str(script))}
            COMP_WORDS=({" ".join(shlex.quote(w) for w in words)}); COMP_CWORD={len(words) - 1}
            COMP_LINE={shlex.quote(line)}; COMP_POINT={len(line)}
            _shtab_hilctl; printf '%s\\n' "${{COMPREPLY[@]}}"
        """
        proc = subprocess.run(["bash", "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=30)
        return proc.stdout.split()

    assert set(shipped_names()) <= set(complete("hilctl run "))
    assert "mine.yaml" in complete("hilctl validate m")
    assert "sim-pid" in complete("hilctl validate sim-p")
    assert "run.mcap" in complete("hilctl info r")
    assert "run.mcap" in complete("hilctl compare run.mcap r")


def test_run_without_the_sim_extra_exits_1_with_the_pip_line() -> None:
    code = textwrap.dedent(
        """
        import sys
        sys.modules["mujoco"] = None  # as when the extra 'sim' is not installed
        from hilctl.cli import main
        sys.exit(main(["run", "sim-pid", "--lockstep", "--duration", "0.1"]))
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert "pip install 'hilctl[sim]'" in proc.stderr and "Traceback" not in proc.stderr


def test_a_by_design_warning_is_one_line_in_validate_and_referred_to_by_run(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from hilctl.config.validate import check_profile

    _, report = check_profile("sim-nominal")
    budget = [w for w in report.warnings if "(37)" in w.message]
    assert len(budget) == 1 and "iota_1" in budget[0].message and "iota_2" in budget[0].message
    assert main(["run", "sim-nominal", "--lockstep", "--duration", "0.05", "--out", str(tmp_path), "--json"]) == 0
    err = capsys.readouterr().err
    assert "(37)" not in err and "hilctl validate sim-nominal" in err


def _readme_command_lines() -> list[str]:
    """Every line of the README's code blocks that runs hilctl (``$`` prompts and comments cut)."""
    lines, inside = [], False
    for line in README.read_text().splitlines():
        if line.startswith("```"):
            inside = not inside
            continue
        command = line.split("  #")[0].strip()
        if inside and re.match(r"^(\.venv/bin/)?hilctl ", command):
            lines.append(command)
        elif inside and "&& .venv/bin/hilctl" in command:
            lines.append(command[command.index(".venv/bin/hilctl") :])
    return lines


#: README lines that need a real arm's bus (socketcan): checked up to opening it
HARDWARE = ("--interface socketcan",)


def _synopsis_tokens(line: str) -> tuple[str, list[str]]:
    words = line.split()
    command = words[1]
    flags = re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", line)
    return command, flags


@pytest.mark.parametrize("line", _readme_command_lines())
def test_every_readme_command_line_names_real_commands_and_flags(line: str) -> None:
    command, flags = _synopsis_tokens(line)
    parsers = subparsers(_parser())
    assert command in parsers, f"README: {line!r}: no command {command!r}"
    if command in ("sim-arm", "gateway"):
        from hilctl_drivers import gateway
        from hilctl_sim import arm_process

        own = (gateway if command == "gateway" else arm_process)._parser()
        known = set(own._option_string_actions)
    else:
        known = set(parsers[command]._option_string_actions)
    assert set(flags) <= known, f"README: {line!r}: unknown flags {set(flags) - known}"


def test_readme_gateway_line_works_as_written(tmp_path: Path) -> None:
    """The line as written, with the TLS files it names made by hilctl's own CA helper: it gets past
    every argument check and stops only at the real bus, which this machine does not have."""
    from hilctl_drivers.tls import create_deployment_credentials

    (line,) = (x for x in _readme_command_lines() if x.startswith("hilctl gateway"))
    assert any(h in line for h in HARDWARE)
    words = shlex.split(line)
    creds = create_deployment_credentials(tmp_path / "pki")
    files = {"--tls-ca": creds.drives.ca, "--tls-cert": creds.drives.certificate, "--tls-key": creds.drives.private_key}
    for flag, path in files.items():
        (tmp_path / words[words.index(flag) + 1]).write_bytes(Path(path).read_bytes())
    with socket.socket() as probe:  # a free port for the line's PORT
        probe.bind(("127.0.0.1", 0))
        port = str(probe.getsockname()[1])
    words = [w.replace("PORT", port) for w in words]
    proc = subprocess.run(
        [sys.executable, "-m", "hilctl", *words[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 1, proc.stderr
    assert "cannot open CAN interface 'socketcan'" in proc.stderr or "socketcan" in proc.stderr
