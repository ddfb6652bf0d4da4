"""What every ``hilctl`` command shares: output helpers, missing extras, "did you mean", completion.

Kept apart from ``hilctl.cli`` so the command table stays a list of thin commands.
"""

from __future__ import annotations

import argparse
import difflib
import importlib.util
import json
import re
import sys
from typing import Any, NoReturn

#: the module each optional extra brings (README "The base install and its extras")
EXTRA_OF_MODULE = {"mujoco": "sim", "matplotlib": "plot", "foxglove": "live", "pyarrow": "export"}
_MISSING_MODULE_RE = re.compile(r"No module named '([A-Za-z0-9_]+)")
_INVALID_CHOICE_RE = re.compile(r"invalid choice: '([^']*)' \(choose from (.*)\)")
_UNRECOGNIZED_RE = re.compile(r"unrecognized arguments: (.*)")


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def err(message: str) -> None:
    sys.stderr.write(f"hilctl: {message}\n")


def extra_hint(module: str, what: str) -> str | None:
    """``WHAT needs the extra 'X': pip install 'hilctl[X]'`` when ``module`` belongs to an extra."""
    extra = EXTRA_OF_MODULE.get(module.split(".")[0])
    return f"{what} needs the extra '{extra}': pip install 'hilctl[{extra}]'" if extra else None


def missing_extra(module: str, what: str) -> bool:
    """True (and says which ``pip install``) when an optional extra's module is not installed."""
    try:
        found = importlib.util.find_spec(module) is not None
    except ValueError:  # a module set to None in sys.modules (how tests make an extra missing)
        found = False
    if found:
        return False
    err(extra_hint(module, what) or f"{what} needs the module {module!r}")
    return True


def import_error_hint(exc: ImportError, what: str) -> str | None:
    """The ``pip install`` line for an import that failed because an extra is missing, if it did."""
    names = [exc.name or ""] if getattr(exc, "name", None) else []
    names += _MISSING_MODULE_RE.findall(str(exc))
    names += [m for m in EXTRA_OF_MODULE if f"'{m}'" in str(exc) or f"import of {m} halted" in str(exc)]
    for name in names:
        hint = extra_hint(name, what)
        if hint is not None:
            return hint
    return None


def _suggest(word: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class SuggestingParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors add "did you mean" for a misspelt choice or flag."""

    def error(self, message: str) -> NoReturn:
        m = _INVALID_CHOICE_RE.search(message)
        if m:
            choices = re.findall(r"'([^']*)'", m.group(2))
            message += _suggest(m.group(1), choices)
        m = _UNRECOGNIZED_RE.search(message)
        if m:
            flags = sorted(self._option_string_actions)
            hints = [
                f"{tok!r}: did you mean {c[0]!r}?"
                for tok in m.group(1).split()
                if tok.startswith("-") and (c := difflib.get_close_matches(tok.split("=")[0], flags, n=1))
            ]
            if hints:
                message += " (" + "; ".join(hints) + ")"
        super().error(message)


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Sub-command name -> its parser."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


#: the completion of a PROFILE argument: the shipped names, and files
_PROFILE_FN = "_hilctl_profiles"


def _profile_preamble(names: list[str]) -> dict[str, str]:
    words = " ".join(names)
    return {
        "bash": f'{_PROFILE_FN}() {{ compgen -W "{words}" -- "$1"; compgen -f -- "$1"; }}\n',
        "zsh": f"{_PROFILE_FN}() {{ _alternative 'profiles:profile:({words})' 'files:file:_files' }}\n",
    }


def tag_completions(parser: argparse.ArgumentParser, profile_names: list[str]) -> dict[str, str]:
    """Mark each argument with what completes it (shtab): shipped profile names where a PROFILE
    goes, folders where a DIR goes, files where any other path goes. Returns shtab's preamble."""
    import shtab

    profile = {"bash": _PROFILE_FN, "zsh": _PROFILE_FN, "tcsh": "f"}
    for sub in subparsers(parser).values():
        for action in sub._actions:
            if action.dest in ("profile", "profiles"):
                action.complete = profile  # type: ignore[attr-defined]
            elif action.metavar == "DIR":
                action.complete = shtab.DIRECTORY  # type: ignore[attr-defined]
            elif action.type is not None and getattr(action.type, "__name__", "") == "Path":
                action.complete = shtab.FILE  # type: ignore[attr-defined]
    return _profile_preamble(profile_names)


class MissingExtra(Exception):
    """A command cannot run without an extra; the ``pip install`` line was already printed (exit 1)."""


def needs_sim_extra(loaded: Any) -> bool:
    """True (hint printed) when the profile runs the virtual arm and MuJoCo is not installed."""
    from hilctl_drivers.link import link_kind

    kind = str(loaded.profile.link.kind)
    return link_kind(kind).plant and missing_extra("mujoco", f"profile {loaded.name!r} (link {kind})")


def by_design(loaded: Any) -> set[tuple[str, str]]:
    """The warnings of a shipped profile as shipped: (path, message) that hold by design, which
    ``validate NAME`` says and ``run`` only refers to."""
    from hilctl.config.loader import resolve
    from hilctl.config.validate import check_profile

    try:
        shipped_path, _ = resolve(loaded.name)
    except Exception:
        return set()
    if shipped_path.resolve() != loaded.source_path.resolve():
        return set()
    _, report = check_profile(loaded.name)
    return {(i.path, i.message) for i in report.warnings}
