"""Controller kinds by name: one module per kind registers everything the rest of hilctl needs of it.

A kind's module calls ``register(ControllerKind(...))`` at import with its parameters model (whose
``kind`` literal names it), its reference implementation, the ``module:Class`` of its compiled core
if it has one (imported only for ``core: compiled``), and its per-joint fields (their lengths must
match the arm). The profile's ``controller`` union, ``build_controller`` and the compiled core's
``warm_up`` all read this table; nothing else lists the kinds.

The built-in kinds' modules are in ``BUILTIN``; another package adds a kind through the
``hilctl.controller`` entry-point group (``name = "package.module"``, a module that registers).
Both are imported on first use of the table.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hilctl.control.base import Controller
from hilctl.control.params import ControllerFields
from hilctl.kinds import KindTable

if TYPE_CHECKING:
    ControllerParams = ControllerFields
    """The profile's ``controller``: at run time the discriminated union of every registered kind."""

ENTRY_POINT_GROUP = "hilctl.controller"

#: the modules of the built-in kinds (each registers itself); the one list to extend for a new one
BUILTIN = (
    "hilctl.control.eso_rbf",
    "hilctl.control.pid",
    "hilctl.control.robust_adaptive",
    "hilctl.control.computed_torque",
)

#: (params, model, trajectory, period_s, kalman) -> controller
Builder = Callable[..., Controller]


@dataclass(frozen=True)
class ControllerKind:
    """What hilctl knows of one controller kind."""

    # pydantic model of its profile section; its ``kind`` field's default is the kind's name
    params: type[ControllerFields]
    # the paper-readable reference implementation
    reference: Builder
    # "module:Class" of the compiled core (same constructor as ``reference``), None if it has none
    compiled: str | None = None
    # fields that hold one value per joint
    per_joint: frozenset[str] = frozenset()

    @property
    def kind(self) -> str:
        name = self.params.model_fields["kind"].default
        if not isinstance(name, str):
            raise TypeError(f"{self.params.__name__}.kind needs a string default (the kind's name)")
        return name

    def builder(self, core: str) -> Builder:
        """The constructor for ``core`` ("compiled" or "reference")."""
        if core == "reference":
            return self.reference
        if self.compiled is None:
            raise ValueError(f"controller kind {self.kind!r} has no compiled core; set controller.core: reference")
        module_name, _, attr = self.compiled.partition(":")
        built: Builder = getattr(importlib.import_module(module_name), attr)
        return built


_TABLE: KindTable[ControllerKind] = KindTable(
    "controller kind", BUILTIN, ENTRY_POINT_GROUP, lambda entry: entry.kind, ValueError
)


def register(entry: ControllerKind) -> ControllerKind:
    """Add a kind (at import of its module); a second kind of the same name is refused."""
    return _TABLE.register(entry)


def kinds() -> Mapping[str, ControllerKind]:
    """Every registered kind, the built-in ones and the entry points' imported on the first call."""
    return _TABLE.entries()


def get(kind: str) -> ControllerKind:
    """The registered ``kind``; ``ValueError`` naming the known ones."""
    return _TABLE.get(kind)


def params_union() -> Any:
    """The profile's ``controller`` type: the registered parameter models, discriminated by ``kind``."""
    return _TABLE.union(lambda entry: entry.params)


def __getattr__(name: str) -> Any:
    if name == "ControllerParams":
        return params_union()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
