"""Load a profile by shipped name or path, apply ``--set key.path=value`` overrides, report errors.

A profile may say ``extends: BASE`` (a shipped profile's name, or a path relative to the file) and
then holds only what differs: its sections are merged over the base's, mapping by mapping (a
mapping whose ``kind`` differs from the base's replaces it whole, as do lists and values, ``null``
included). So the shipped sim profiles describe the arm and the plant once (``sim-nominal``,
``sim-uncertain``) and each says what it changes.

Every problem becomes one line ``FILE: field.path: reason`` in a ``ProfileError`` (no traceback
text), so ``hilctl validate`` and ``hilctl run`` can print it as is and exit 1.
"""

from __future__ import annotations

import copy
import difflib
import importlib.resources
import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from hilctl.bounds import out_of_bounds
from hilctl.config import strict_yaml
from hilctl.config.profile import Profile
from hilctl.exceptions import ProfileError

_SHIPPED_PACKAGE = "hilctl.configs"
#: the key that names a profile's base; read by the loader, never part of the model
EXTENDS = "extends"
#: how many bases a chain may have (a profile extending itself through others is refused anyway)
MAX_EXTENDS = 8


#: which file set each key path of a merged profile (a path's deepest listed prefix is its file)
Origins = dict[tuple[str, ...], Path]


@dataclass(frozen=True)
class LoadedProfile:
    """A validated profile and where it came from (for messages and the log's metadata)."""

    profile: Profile
    source_path: Path
    name: str
    overrides: tuple[str, ...] = field(default=())


def _shipped_dir() -> Path:
    return Path(str(importlib.resources.files(_SHIPPED_PACKAGE)))


def shipped_names() -> list[str]:
    """Names of the profiles in ``configs/``, sorted."""
    return sorted(p.stem for p in _shipped_dir().glob("*.yaml"))


def resolve(name_or_path: str) -> tuple[Path, str]:
    """(file, profile name): a shipped name without suffix, else a path to a YAML file."""
    shipped = _shipped_dir() / f"{name_or_path}.yaml"
    if "/" not in name_or_path and not name_or_path.endswith((".yaml", ".yml")) and shipped.is_file():
        return shipped, name_or_path
    path = Path(name_or_path)
    if path.is_file():
        return path, path.stem
    close = difflib.get_close_matches(name_or_path, shipped_names(), n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ProfileError(
        f"{name_or_path}: no such profile file or shipped profile{hint} (shipped: {', '.join(shipped_names())})"
    )


def _yaml_problem(e: yaml.YAMLError) -> str:
    mark = getattr(e, "problem_mark", None)
    where = f"line {mark.line + 1} column {mark.column + 1}: " if mark is not None else ""
    reason = getattr(e, "problem", None) or str(e)
    return f"{where}invalid YAML: {reason}"


def _read_text(path: Path) -> str:
    """The file as UTF-8 text, refusing what is not a small regular UTF-8 file."""
    try:
        with open(path, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise ProfileError(f"{path}: not a regular file")
            raw = f.read(strict_yaml.MAX_BYTES + 1)
    except OSError as e:
        raise ProfileError(f"{path}: cannot read: {e.strerror}") from None
    if len(raw) > strict_yaml.MAX_BYTES:
        raise ProfileError(f"{path}: larger than {strict_yaml.MAX_BYTES} bytes; not a profile")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise ProfileError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{raw[e.start]:02x} at offset "
            f"{e.start}); save the profile as UTF-8"
        ) from None


def _read_yaml(path: Path) -> dict[str, Any]:
    text = _read_text(path)
    try:
        data = strict_yaml.load(text)
    except yaml.YAMLError as e:
        raise ProfileError(f"{path}: {_yaml_problem(e)}") from None
    except RecursionError:  # a structure the limits did not foresee: still bad input, not a crash
        raise ProfileError(f"{path}: invalid YAML: nested too deeply") from None
    if not isinstance(data, dict):
        raise ProfileError(f"{path}: a profile is a mapping of sections, got {type(data).__name__}")
    return data


def merge(
    base: dict[str, Any],
    over: dict[str, Any],
    origins: Origins | None = None,
    source: Path | None = None,
    prefix: tuple[str, ...] = (),
) -> dict[str, Any]:
    """``over`` laid on ``base``: mappings merge key by key, unless their ``kind`` differs (then, like
    lists and values, ``over``'s replaces ``base``'s). Each key ``over`` sets is recorded in
    ``origins`` as ``source``'s (what it replaced, the base's record of it goes)."""
    out = dict(base)
    for key, value in over.items():
        below = out.get(key)
        here = (*prefix, str(key))
        if (
            isinstance(value, dict)
            and isinstance(below, dict)
            and value.get("kind", below.get("kind")) == below.get("kind")
        ):
            out[key] = merge(below, value, origins, source, here)
        else:
            out[key] = value
            if origins is not None and source is not None:
                _set_origin(origins, here, source)
    return out


def _set_origin(origins: Origins, keys: tuple[str, ...], source: Path) -> None:
    """``keys`` (and all below it) now come from ``source``."""
    for below in [k for k in origins if k[: len(keys)] == keys]:
        del origins[below]
    origins[keys] = source


def _base_path(name: str, child: Path) -> Path:
    """The file ``extends: name`` means in ``child``: a shipped profile, else a path beside the child."""
    shipped = _shipped_dir() / f"{name}.yaml"
    if "/" not in name and not name.endswith((".yaml", ".yml")) and shipped.is_file():
        return shipped
    path = child.parent / name
    if path.is_file():
        return path
    raise ProfileError(
        f"{child}: {EXTENDS}: {name!r} is neither a shipped profile ({', '.join(shipped_names())}) "
        f"nor a file beside {child.name}"
    )


def read_resolved(path: Path, chain: tuple[Path, ...] = (), origins: Origins | None = None) -> dict[str, Any]:
    """The profile file as data, its ``extends`` chain merged in (base first); ``origins``, when
    given, is filled with the file each key path came from."""
    data = _read_yaml(path)
    if EXTENDS not in data:
        if origins is not None:
            origins.update({(str(k),): path for k in data})
        return data
    name = data.pop(EXTENDS)
    if not isinstance(name, str) or not name.strip():
        raise ProfileError(f"{path}: {EXTENDS}: a profile name or a file path, got {name!r}")
    base = _base_path(name, path)
    here = (*chain, path.resolve())
    if base.resolve() in here:
        cycle = " -> ".join(p.name for p in (*here, base))
        raise ProfileError(f"{path}: {EXTENDS}: {name!r} closes a cycle ({cycle})")
    if len(here) > MAX_EXTENDS:
        raise ProfileError(f"{path}: {EXTENDS}: more than {MAX_EXTENDS} bases in a chain")
    return merge(read_resolved(base, here, origins), data, origins, path)


def apply_override(data: dict[str, Any], override: str) -> None:
    """Set ``key.path=value`` in ``data`` in place; value is a YAML scalar or list; ints index lists."""
    path, sep, raw = override.partition("=")
    keys = path.strip().split(".")
    if not sep or not path.strip() or any(not k for k in keys):
        raise ValueError("expected key.path=value, e.g. deployment.rate_hz=500")
    try:
        value = strict_yaml.load(raw) if raw.strip() else ""
    except yaml.YAMLError as e:
        shown = raw if len(raw) <= 60 else raw[:57] + "..."
        raise ValueError(f"value {shown!r} is not a YAML scalar or list: {_yaml_problem(e)}") from None
    except RecursionError:
        raise ValueError("value nested too deeply") from None
    node: Any = data
    for depth, key in enumerate(keys):
        last = depth == len(keys) - 1
        where = ".".join(keys[:depth]) or "the profile"
        if isinstance(node, list):
            if not key.lstrip("-").isdigit():
                raise ValueError(f"{where} is a list; {key!r} is not an index")
            index = int(key)
            if not -len(node) <= index < len(node):
                raise ValueError(f"{where} has {len(node)} entries; index {index} is out of range")
            if last:
                node[index] = value
            else:
                node = node[index]
        elif isinstance(node, dict):
            if last:
                node[key] = value
            else:
                if node.get(key) is None:  # an absent or null section: create it
                    node[key] = {}
                node = node[key]
        else:
            raise ValueError(f"{where} is a value ({node!r}), it has no field {key!r}")


def _user_path(loc: tuple[int | str, ...], data: Any) -> list[str]:
    """pydantic's loc as the user's key path, without the union tags it inserts (e.g. 'eso-rbf')."""
    parts: list[str] = []
    node = data
    for item in loc:
        if isinstance(node, dict) and item not in node and node.get("kind") == item:
            continue  # discriminated-union tag, not a key of the file
        parts.append(str(item))
        if isinstance(node, dict):
            node = node.get(item)
        elif isinstance(node, list) and isinstance(item, int) and 0 <= item < len(node):
            node = node[item]
        else:
            node = None
    return parts


def _origin_note(keys: list[str], origins: Origins, source: Path) -> str:
    """`` (from BASE)`` when the key path's value came from an ``extends`` base, else ""."""
    for depth in range(len(keys), 0, -1):
        origin = origins.get(tuple(keys[:depth]))
        if origin is not None:
            return f" (from {origin.name})" if origin.resolve() != source.resolve() else ""
    return ""


def error_lines(exc: ValidationError, data: dict[str, Any], source: str, origins: Origins | None = None) -> list[str]:
    """One ``FILE: field.path: reason`` line per pydantic error, naming the ``extends`` base a
    field's value came from (``origins``, from ``read_resolved``)."""
    lines: list[str] = []
    for err in exc.errors(include_url=False):
        keys = _user_path(tuple(err["loc"]), data)
        path = ".".join(keys)
        note = _origin_note(keys, origins, Path(source)) if origins else ""
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        elif err["type"] not in ("missing", "value_error", "assertion_error") and "input" in err:
            shown = repr(err["input"])
            msg = f"{msg} (got {shown if len(shown) <= 60 else shown[:57] + '...'})"
        if path:
            lines.extend(f"{source}: {path}: {m}{note}" for m in msg.split("\n"))
        else:  # a whole-profile check: its message lines start with the field path
            lines.extend(f"{source}: {m}" for m in msg.split("\n"))
    return lines


def load_profile(name_or_path: str, overrides: Sequence[str] = ()) -> LoadedProfile:
    """Read, override and validate a profile; any problem raises ``ProfileError`` listing all of them."""
    path, name = resolve(name_or_path)
    origins: Origins = {}
    data = copy.deepcopy(read_resolved(path, origins=origins))
    problems = []
    for o in overrides:
        try:
            apply_override(data, o)
        except ValueError as e:
            problems.append(f"{path}: --set {o}: {e}")
        else:
            _set_origin(origins, tuple(o.partition("=")[0].strip().split(".")), path)
    if problems:
        raise ProfileError("\n".join(problems))
    try:
        profile = Profile.model_validate(data)
    except ValidationError as e:
        raise ProfileError("\n".join(error_lines(e, data, str(path), origins))) from None
    except RecursionError:
        raise ProfileError(f"{path}: nested too deeply") from None
    if problems := out_of_bounds(profile):  # numbers of models outside this package (controller, faults)
        raise ProfileError("\n".join(f"{path}: {p}" for p in problems))
    return LoadedProfile(profile, path, name, tuple(overrides))


def list_profiles() -> list[tuple[str, str]]:
    """(name, description) of every shipped profile."""
    out = []
    for name in shipped_names():
        data = read_resolved(_shipped_dir() / f"{name}.yaml")
        out.append((name, str(data.get("description", "")).strip()))
    return out


def profile_yaml(profile: Profile) -> str:
    """The resolved profile (every default filled in) as YAML that loads back to an equal profile."""
    text: str = yaml.safe_dump(profile.model_dump(mode="json"), sort_keys=False, default_flow_style=None)
    return text
