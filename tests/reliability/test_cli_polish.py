"""The CLI as written in the README: pass-through commands, help, completion, suggestions, JSON keys."""

from __future__ import annotations

import argparse
import json

import pytest

from hilctl.cli import _parser, main


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_option_has_help() -> None:
    for name, sub in _subparsers(_parser()).items():
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
                continue
            assert action.help, f"hilctl {name} {action.option_strings or action.dest}: no help text"


@pytest.mark.parametrize("command", ["sim-arm", "gateway"])
def test_passthrough_commands_take_their_own_options(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    """``hilctl sim-arm --config ...`` as the README writes it reaches the module's parser."""
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "--zenoh-listen" in capsys.readouterr().out


def test_sim_arm_config_option_is_recognised(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["sim-arm", "--config", "/nonexistent/arm.json", "--zenoh-listen", "tcp/127.0.0.1:1"])
    assert rc == 2 and "bad config /nonexistent/arm.json" in capsys.readouterr().err


def test_other_commands_still_refuse_unknown_arguments() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["profiles", "--bogus"])
    assert exc.value.code == 2


@pytest.mark.parametrize("shell", ["bash", "zsh"])
def test_completion_script(shell: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", shell]) == 0
    script = capsys.readouterr().out
    assert "hilctl" in script and "validate" in script and "--lockstep" in script


def test_profile_typo_gets_a_suggestion(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "sim-nomnal"]) == 1
    assert "did you mean 'sim-nominal'?" in capsys.readouterr().err


def test_validate_json_has_the_same_keys_valid_or_not(capsys: pytest.CaptureFixture[str]) -> None:
    main(["validate", "--json", "kinova-gen2", "no-such-profile"])
    good, bad = json.loads(capsys.readouterr().out)
    assert set(good) == set(bad) == {"profile", "source", "valid", "errors", "warnings", "margins"}
    assert good["valid"] is True and bad["valid"] is False
    assert set(bad["errors"][0]) == set(good["warnings"][0]) == {"level", "path", "message"}


def test_live_address_forms() -> None:
    a = _parser().parse_args(["run", "--live"])
    assert a.live == ("127.0.0.1", 8765)
    assert _parser().parse_args(["run", "--live", "9000"]).live == ("127.0.0.1", 9000)
    assert _parser().parse_args(["run", "sim-pid", "--live", "0.0.0.0:8766"]).live == ("0.0.0.0", 8766)
    with pytest.raises(SystemExit):
        _parser().parse_args(["run", "--live", "sim-pid"])  # a profile is not an address


def test_summary_prints_tables_not_dicts(capsys: pytest.CaptureFixture[str]) -> None:
    from hilctl.daemon.console import Console

    Console().summary(
        {"log": "x.mcap", "joints": ["a"], "rmse_rad": [0.1], "watchdog": {"overrun": 3, "torque_bound": 0},
         "loop": {"lateness_p99_s": 1e-3}, "cycles": 10}
    )  # fmt: skip
    out = capsys.readouterr().out
    assert "{" not in out and "overrun" in out and "1000 us" in out
