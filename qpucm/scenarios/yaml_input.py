"""The one YAML reader of scenario input (files and ``--set`` values), bounded before
anything is built.

PyYAML's safe loader still expands aliases without limit, recurses once per nesting level
and holds every node of a document in memory. Here, before a single Python object is
constructed:

* the text is at most :data:`MAX_FILE_BYTES` (a file is not even read beyond it);
* nesting is at most :data:`MAX_DEPTH` levels, counted through aliases;
* the document, with every alias expanded, has at most :data:`MAX_NODES` nodes (an alias
  bomb of any depth is refused when its size passes the bound, in time linear in the text),
  and no alias refers to its own ancestor.

Scalars follow YAML 1.1 as PyYAML reads it, except that ``1e-4`` (no dot) is a number, and a
scalar that looks like a number but is not one (``-e5``, ``0b_``, ``2001-13-45``) stays a
string, so the field that reads it reports a type error instead of a crash.
"""

from __future__ import annotations

import re
from pathlib import Path as FsPath
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, SequenceNode

from qpucm.exceptions import ConfigError

MAX_FILE_BYTES = 256 * 1024
"""Largest scenario text, bytes (long paths belong in a CSV file: ``path.type: csv``)."""
MAX_DEPTH = 32
"""Deepest nesting of lists and mappings (a scenario needs about 6)."""
MAX_NODES = 20_000
"""Most nodes (scalars, lists, mappings) in a document with its aliases expanded."""


class InputBoundError(yaml.YAMLError):
    """A document passes one of the bounds of this module."""


try:  # libyaml: events parsed in C, 10x faster than PyYAML's scanner
    from yaml._yaml import CParser as _CParser
except ImportError:  # pragma: no cover - PyYAML without libyaml
    _CParser = None  # type: ignore[misc,assignment]

if _CParser is not None:

    class _SafeEvents(
        yaml.composer.Composer,
        _CParser,  # type: ignore[misc]
        yaml.constructor.SafeConstructor,
        yaml.resolver.Resolver,
    ):
        """libyaml's events with PyYAML's composer, safe constructor and resolver (the
        composer in Python, so that the bounds below can be counted while it runs)."""

        def __init__(self, stream: str) -> None:
            _CParser.__init__(self, stream)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)
            yaml.composer.Composer.__init__(self)

else:  # pragma: no cover - PyYAML without libyaml
    _SafeEvents = yaml.SafeLoader  # type: ignore[misc,assignment]


class BoundedLoader(_SafeEvents):
    """A safe loader that counts nesting depth and nodes while it composes."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:  # type: ignore[override]
        self._depth += 1
        self._nodes += 1
        if self._depth > MAX_DEPTH:
            raise InputBoundError(f"nested deeper than {MAX_DEPTH} levels{self._where()}")
        if self._nodes > MAX_NODES:
            raise InputBoundError(f"more than {MAX_NODES} values{self._where()}")
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def _where(self) -> str:
        event = self.peek_event()
        mark = getattr(event, "start_mark", None)
        return f" (line {mark.line + 1})" if mark is not None else ""

    def get_single_node(self) -> Node | None:  # type: ignore[override]
        node = super().get_single_node()
        if node is not None:
            _expanded_size(node, 1, {}, set())
        return node


def _expanded_size(node: Node, depth: int, memo: dict[int, tuple[int, int]], path: set[int]) -> int:
    """Nodes under ``node`` with aliases expanded; raises past the bounds.

    ``memo`` maps a node id to (size, height); ``path`` holds the ids of the node's ancestors
    (an alias to one of them would be an infinite document).
    """
    key = id(node)
    if key in path:
        raise InputBoundError("an alias refers to a value that contains it (infinite nesting)")
    if key not in memo:
        children: list[Node] = []
        if isinstance(node, SequenceNode):
            children = list(node.value)
        elif isinstance(node, MappingNode):
            children = [n for pair in node.value for n in pair]
        path.add(key)
        size, height = 1, 1
        for child in children:
            size += _expanded_size(child, depth + 1, memo, path)
            height = max(height, 1 + memo[id(child)][1])
            if size > MAX_NODES:
                raise InputBoundError(f"more than {MAX_NODES} values once aliases are expanded")
        path.discard(key)
        memo[key] = (size, height)
    size, height = memo[key]
    if depth - 1 + height > MAX_DEPTH:
        raise InputBoundError(f"nested deeper than {MAX_DEPTH} levels once aliases are expanded")
    return size


_NUMBER_WITHOUT_DOT = re.compile(
    r"""^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$""", re.X
)
BoundedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", _NUMBER_WITHOUT_DOT, list("-+0123456789.")
)


def _lenient(tag: str) -> None:
    """Keep a scalar that fails to convert under ``tag`` as its string."""
    construct = yaml.SafeLoader.yaml_constructors[tag]

    def constructor(loader: yaml.SafeLoader, node: Node) -> Any:
        try:
            return construct(loader, node)
        except (ValueError, OverflowError, TypeError):
            return loader.construct_scalar(node)  # type: ignore[arg-type]

    BoundedLoader.add_constructor(tag, constructor)


for _tag in ("int", "float", "timestamp"):
    _lenient(f"tag:yaml.org,2002:{_tag}")


def parse_yaml(text: str, where: str) -> Any:
    """The value of the YAML ``text``; ConfigError naming ``where`` if it is not valid or
    passes a bound."""
    if len(text) > MAX_FILE_BYTES:
        raise ConfigError(where, f"is longer than {MAX_FILE_BYTES} characters")
    loader: BoundedLoader | None = None
    try:
        loader = BoundedLoader(text)  # the reader already rejects control characters
        return loader.get_single_data()
    except InputBoundError as err:
        raise ConfigError(where, f"is refused: {err}") from None
    except yaml.YAMLError as err:
        raise ConfigError(where, f"is not valid YAML: {str(err).splitlines()[0]}") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml_file(path: FsPath) -> Any:
    """The value of a YAML file, read only if it is a regular file of at most
    :data:`MAX_FILE_BYTES` bytes of UTF-8."""
    where = str(path)
    if not path.is_file():
        raise ConfigError(where, "is not a file")
    with open(path, "rb") as f:
        data = f.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(
            where,
            f"is larger than {MAX_FILE_BYTES // 1024} KiB; put long paths in a CSV file "
            "(path.type: csv)",
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(where, f"is not valid YAML: not UTF-8 ({err.reason})") from None
    return parse_yaml(text, where)
