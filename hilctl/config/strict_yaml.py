"""YAML for profiles: safe tags only, no duplicate keys, YAML 1.2 booleans, bounded aliases and depth.

PyYAML's ``safe_load`` keeps the last of two equal keys (``torque_limit_nm: 40`` then ``300`` ran
at 300), reads ``off``/``on``/``yes``/``no`` as booleans (YAML 1.1, so ``policy: off`` became
``False``), and expands alias bombs that pydantic then walks for 15-30 s; 500 nested lists ran
out of Python stack. This loader refuses the first, treats only ``true``/``false`` as booleans
(YAML 1.2 core schema; pydantic still reads ``yes``/``no``/``on``/``off`` strings in bool fields),
and counts aliases, nesting depth and the expanded node count while composing.
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, Node, SequenceNode

MAX_ALIASES = 100
"""Aliases per document (a profile needs a handful at most)."""
MAX_DEPTH = 32
"""Nesting depth of collections (the deepest shipped profile field sits at depth 5)."""
MAX_NODES = 100_000
"""Nodes of the document with every alias expanded (what pydantic and deepcopy will walk)."""
MAX_BYTES = 1024 * 1024
"""Size of a profile file or one ``--set`` value."""

_BOOL_12 = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")


class LimitError(yaml.YAMLError):  # PyYAML ships no types
    """A document beyond one of the limits above; ``problem_mark`` says where."""

    def __init__(self, problem: str, mark: yaml.Mark | None) -> None:
        super().__init__(problem)
        self.problem = problem
        self.problem_mark = mark


class StrictLoader(yaml.SafeLoader):
    """``SafeLoader`` with the rules of the module docstring."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._aliases = 0
        self._depth = 0

    def _mark(self) -> yaml.Mark | None:
        mark: yaml.Mark | None = self.peek_event().start_mark  # type: ignore[no-untyped-call]
        return mark

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise LimitError(f"more than {MAX_ALIASES} aliases (*name) in one document", self._mark())
        elif self.check_event(yaml.SequenceStartEvent, yaml.MappingStartEvent):
            if self._depth >= MAX_DEPTH:
                raise LimitError(f"nested deeper than {MAX_DEPTH} levels", self._mark())
            self._depth += 1
            try:
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1
        return super().compose_node(parent, index)

    def construct_document(self, node: Node) -> Any:
        _check_expanded_size(node)
        return super().construct_document(node)

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, Node] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:
                raise ConstructorError(
                    "while constructing a mapping",
                    node.start_mark,
                    "a mapping key must be a scalar",
                    key_node.start_mark,
                ) from None
            if first is not None:
                raise ConstructorError(
                    None,
                    None,
                    f"duplicate key {key!r} (first at line {first.start_mark.line + 1}); "
                    "a repeated key would silently override the first",
                    key_node.start_mark,
                )
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)


def _check_expanded_size(root: Node) -> None:
    """Refuse a document whose alias-expanded tree exceeds ``MAX_NODES`` (linear time: sizes memoised)."""
    sizes: dict[int, int] = {}

    def size(node: Node) -> int:
        known = sizes.get(id(node))
        if known is not None:
            return known
        sizes[id(node)] = MAX_NODES + 1  # in progress: a recursive alias counts as endless
        total = 1
        if isinstance(node, SequenceNode):
            total += sum(size(child) for child in node.value)
        elif isinstance(node, MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        if total > MAX_NODES:  # raised at the innermost node that crosses the limit
            raise LimitError(
                f"more than {MAX_NODES} values once aliases are expanded (an alias bomb?)", node.start_mark
            )
        sizes[id(node)] = total
        return total

    size(root)


# YAML 1.2 core booleans only: drop 1.1's yes/no/on/off (and y/n) from the implicit resolvers
StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
StrictLoader.add_implicit_resolver("tag:yaml.org,2002:bool", _BOOL_12, list("tTfF"))


def load(text: str) -> Any:
    """One YAML document under the strict rules (``yaml.YAMLError`` with a mark on a violation)."""
    if len(text) > MAX_BYTES:
        raise LimitError(f"larger than {MAX_BYTES} bytes", None)
    loader = StrictLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


__all__ = ["MAX_ALIASES", "MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "LimitError", "StrictLoader", "load"]
