"""The README and docs/ say only what the tree holds: file paths exist, command lines name real
commands and flags, profile field names resolve, and docs/profiles.md names every profile field.

A renamed file, flag or field fails here until the docs follow. The README's own command lines are
also run through their flags by ``tests/reliability/test_cli_tools.py``.
"""

from __future__ import annotations

import itertools
import re
import types
import typing
from collections.abc import Iterator
from pathlib import Path

import pytest
from pydantic import BaseModel

from hilctl.checks import BUILTIN, Check, section_model
from hilctl.checks import kinds as check_kinds
from hilctl.cli import _parser
from hilctl.cli_support import subparsers
from hilctl.config.profile import Profile
from hilctl.control.registry import kinds
from hilctl_drivers.link import link_kinds

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: folders of the repository a path in the docs may start with
TOP = {p.name for p in ROOT.iterdir() if p.is_dir() and not p.name.startswith(".")} | {".ci"}
#: written by a run, not part of the tree
RUNTIME = ("logs/",)
CODE_SPAN = re.compile(r"`([^`\n]+)`")
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")
PATHLIKE = re.compile(r"^[A-Za-z0-9_.\-/]+$")


def _text(doc: Path) -> str:
    return doc.read_text(encoding="utf-8")


def _paths(doc: Path) -> Iterator[tuple[str, Path]]:
    """(as written, where it must be) for every repository path the document names."""
    text = _text(doc)
    for m in LINK.finditer(text):
        target = m.group(1)
        if not re.match(r"^[a-z]+:", target):  # not a URL
            yield target, (doc.parent / target)
    for m in CODE_SPAN.finditer(text):
        token = m.group(1).strip().rstrip(":,.")
        if "/" in token and PATHLIKE.match(token) and token.split("/", 1)[0] in TOP and not token.startswith(RUNTIME):
            yield token, ROOT / token


CONFLICT_MARKER = re.compile(r"^(<{7} |={7}$|>{7} )", re.MULTILINE)


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: d.name)
def test_no_merge_conflict_is_left_in_the_text(doc: Path) -> None:
    """A merge that kept both sides' rows leaves markers a reader (and a Markdown table) trips on."""
    found = [m.group(0) for m in CONFLICT_MARKER.finditer(_text(doc))]
    assert not found, f"{doc.name}: conflict markers {found}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: d.name)
def test_every_named_path_exists(doc: Path) -> None:
    missing = sorted({written for written, path in _paths(doc) if not path.exists()})
    assert not missing, f"{doc.name} names paths that do not exist: {missing}"


def _command_lines(doc: Path) -> Iterator[str]:
    """Lines of the document's code blocks that run hilctl (comments cut)."""
    inside = False
    for line in _text(doc).splitlines():
        if line.startswith("```"):
            inside = not inside
            continue
        command = line.split("  #")[0].strip().removeprefix("$ ")
        if inside and re.match(r"^(\.venv/bin/)?hilctl [a-z]", command):
            yield command.removeprefix(".venv/bin/")


@pytest.mark.parametrize("doc", [d for d in DOCS if d.parent.name == "docs"], ids=lambda d: d.name)
def test_every_command_line_names_real_commands_and_flags(doc: Path) -> None:
    parsers = subparsers(_parser())
    for line in _command_lines(doc):
        command = line.split()[1]
        assert command in parsers, f"{doc.name}: {line!r}: no command {command!r}"
        if command in ("sim-arm", "gateway"):
            continue  # their own parsers; the README's lines of them are checked by test_cli_tools
        flags = set(re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", line))
        known = set(parsers[command]._option_string_actions)
        assert flags <= known, f"{doc.name}: {line!r}: unknown flags {sorted(flags - known)}"


def _models(annotation: object) -> Iterator[type[BaseModel]]:
    """The pydantic models an annotation may hold (through unions, tuples, Annotated, Optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        yield annotation
        return
    for arg in typing.get_args(annotation):
        yield from _models(arg)


def _section_models() -> dict[str, list[type[BaseModel]]]:
    """Each profile section's models; the registries' kinds for ``controller``, ``link`` and ``watchdogs``."""
    out = {name: list(_models(f.annotation)) for name, f in Profile.model_fields.items()}
    out["controller"] = [k.params for k in kinds().values()]
    out["link"] = [k.options for k in link_kinds().values()]
    out["watchdogs"] = [section_model()]
    return out


def _resolves(models: list[type[BaseModel]], parts: list[str]) -> bool:
    if not parts:
        return True
    head, rest = parts[0], parts[1:]
    if head.isdigit() or head == "N":  # a list index (``arm.joints.0``, ``arm.joints.N``)
        return _resolves(models, rest) if models else not rest
    for model in models:
        field = model.model_fields.get(head)
        if field is not None and _resolves(list(_models(field.annotation)), rest):
            return True
    return not models and not parts  # a leaf value has no fields


def _field_names(doc: Path) -> Iterator[str]:
    """Dotted profile paths the document names: ``section.field...`` in code spans and ``--set`` lines."""
    sections = set(Profile.model_fields)
    for m in CODE_SPAN.finditer(_text(doc)):
        for token in re.findall(r"(?<![\w./-])([a-z_]+(?:\.[A-Za-z0-9_]+)+)", m.group(1)):
            if token.split(".", 1)[0] in sections and not token.endswith((".py", ".md", ".yaml")):
                yield token


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: d.name)
def test_every_named_profile_field_exists(doc: Path) -> None:
    sections = _section_models()
    unknown = sorted({t for t in _field_names(doc) if not _resolves(sections[t.split(".")[0]], t.split(".")[1:])})
    assert not unknown, f"{doc.name} names profile fields that do not exist: {unknown}"


def _leaf_fields(models: list[type[BaseModel]], seen: set[type[BaseModel]]) -> Iterator[str]:
    for model in models:
        if model in seen:
            continue
        seen.add(model)
        for name, field in model.model_fields.items():
            yield name
            yield from _leaf_fields(list(_models(field.annotation)), seen)


def test_profiles_md_names_every_profile_field() -> None:
    """docs/profiles.md's promise: every field of every section (every registered kind's too)."""
    text = _text(ROOT / "docs" / "profiles.md")
    named = {w for span in CODE_SPAN.findall(text) for w in re.findall(r"[A-Za-z0-9_]+", span)}
    fields = set(_leaf_fields([m for ms in _section_models().values() for m in ms], set()))
    missing = sorted(fields - named - {"kind"})
    assert not missing, f"docs/profiles.md does not name these profile fields: {missing}"


def test_the_model_walk_sees_the_registered_kinds() -> None:
    """A guard on the walk itself: unions resolve to their members, kinds come from the registries."""
    sections = _section_models()
    assert _resolves(sections["controller"], ["K1"]) and _resolves(sections["controller"], ["kp"])
    assert _resolves(sections["link"], ["bus", "zenoh", "tls", "peer_common_name"])
    assert set(section_model().model_fields) == set(check_kinds()) and len(check_kinds()) >= 10
    assert _resolves(sections["watchdogs"], ["overrun", "overrun_k_in_a_row"])
    assert not _resolves(sections["deployment"], ["rate"])
    assert isinstance(typing.get_args(Profile.model_fields["sim"].annotation), tuple)
    assert types.NoneType in typing.get_args(Profile.model_fields["sim"].annotation)


def test_the_docs_count_the_built_in_checks_and_their_orders() -> None:
    """docs/profiles.md's count of built-in checks and modules, and CheckKind's note on their
    ``order``, say what the registry holds."""
    builtin = [k for k in check_kinds().values() if k.bit in set(Check)]
    modules = {k.build.__module__ for k in builtin} | set(BUILTIN)
    assert len(modules) == len(BUILTIN)
    said = f"`hilctl.checks`: {len(builtin)} built in, from {len(BUILTIN)} modules under"
    assert said in " ".join(_text(ROOT / "docs" / "profiles.md").split())
    orders = sorted(k.order for k in builtin)
    last = max(builtin, key=lambda k: k.order)
    note = f"built-in: {orders[0]} .. {orders[-2]} in steps of 10, {last.key} last at {last.order}"
    assert note in (ROOT / "hilctl" / "checks" / "base.py").read_text(encoding="utf-8")
    assert all(b - a == 10 for a, b in itertools.pairwise(orders[:-1]))
