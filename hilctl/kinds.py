"""A table of extension kinds by name, filled by the modules that define them.

The controller registry (``hilctl.control.registry``) and the link registry (``hilctl_drivers.link``)
are each one ``KindTable``: a kind's module calls ``register`` at import; ``entries()`` imports the
built-in modules and those named in an entry-point group on first use; ``union`` is the profile
section's pydantic discriminated union of the kinds' models.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points
from types import MappingProxyType
from typing import Annotated, Any, Generic, TypeVar, Union

from pydantic import BaseModel, Field

E = TypeVar("E")


class KindTable(Generic[E]):
    """Kinds of one extension point: ``what`` names it in messages ("controller kind")."""

    def __init__(
        self,
        what: str,
        builtin: tuple[str, ...],
        group: str,
        name_of: Callable[[E], str],
        unknown: Callable[[str], Exception],
    ) -> None:
        self.what, self.builtin, self.group = what, builtin, group
        self._name_of, self._unknown = name_of, unknown
        self._entries: dict[str, E] = {}
        self._loaded = False

    def register(self, entry: E) -> E:
        """Add a kind (at import of its module); a second, different kind of the same name is refused."""
        name = self._name_of(entry)
        known = self._entries.get(name)
        if known is not None and known != entry:
            raise ValueError(f"{self.what} {name!r} is registered twice")
        self._entries[name] = entry
        return entry

    def entries(self) -> Mapping[str, E]:
        """Every registered kind; the built-in modules and the entry points' are imported on the first call."""
        if not self._loaded:
            self._loaded = True
            for module_name in self.builtin:
                importlib.import_module(module_name)
            for ep in entry_points(group=self.group):
                importlib.import_module(ep.value)
        return MappingProxyType(self._entries)

    def get(self, name: str) -> E:
        """The registered kind ``name``; the table's error names the known ones."""
        table = self.entries()
        try:
            return table[name]
        except KeyError:
            raise self._unknown(f"unknown {self.what} {name!r}; known: {', '.join(sorted(table))}") from None

    def union(self, model_of: Callable[[E], type[BaseModel]]) -> Any:
        """The registered kinds' models as one pydantic union discriminated by ``kind``."""
        models = tuple(model_of(e) for e in self.entries().values())
        return Annotated[Union[models], Field(discriminator="kind")]  # noqa: UP007 (a runtime tuple of types)
