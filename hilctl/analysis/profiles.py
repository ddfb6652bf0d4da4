"""The profile a log stores (attachment ``profile.yaml``): as data, as a model, and as a diff."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import yaml

from hilctl.recorder.reader import RunLog
from hilctl.recorder.writer import PROFILE_ATTACHMENT

if TYPE_CHECKING:
    from hilctl.config.profile import Profile


def stored_text(attachments: Mapping[str, bytes]) -> str | None:
    data = attachments.get(PROFILE_ATTACHMENT)
    return data.decode("utf-8", "replace") if data is not None else None


def profile_hash(text: str) -> str:
    """sha256 of the stored profile's bytes: two logs with one hash ran one resolved profile."""
    return hashlib.sha256(text.encode()).hexdigest()


def stored_data(log: RunLog) -> dict[str, Any] | None:
    """The resolved profile the run used, as a mapping (None when the log has none)."""
    text = stored_text(log.attachments)
    if text is None:
        return None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return data if isinstance(data, dict) else None


def stored_profile(log: RunLog) -> Profile | None:
    """The stored profile as the model (None when absent or from an incompatible hilctl)."""
    from pydantic import ValidationError

    from hilctl.config.profile import Profile  # pydantic models: imported only by who needs them

    data = stored_data(log)
    if data is None:
        return None
    try:
        return Profile.model_validate(data)
    except ValidationError:
        return None


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; lists stay values (they are compared whole)."""
    if not isinstance(data, dict):
        return {prefix: data}
    out: dict[str, Any] = {}
    for key, value in data.items():
        out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def profile_diff(profiles: list[dict[str, Any] | None]) -> dict[str, list[Any]]:
    """Field path -> its value in each profile, for the fields that differ (absent = None)."""
    flat = [flatten(p) if p is not None else {} for p in profiles]
    keys = sorted(set().union(*flat))
    rows = {k: [f.get(k) for f in flat] for k in keys}
    return {k: v for k, v in rows.items() if any(x != v[0] for x in v[1:])}
