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

The document must also be unambiguous:

* a key given twice in one mapping is refused, naming the key and both lines (YAML says keys
  are unique; PyYAML silently keeps the last value);
* plain scalars whose meaning differs between YAML 1.1 (what PyYAML implements) and YAML 1.2
  are refused with a message saying what to write instead, rather than read either way:
  integers with a leading zero (``010`` is 8 in 1.1, 10 in 1.2), ``0o10`` and ``0b10``,
  sexagesimal numbers (``1:30`` is 90 in 1.1), digits with underscores (``1_000``) and the
  booleans ``yes``/``no``/``on``/``off`` (strings in 1.2). Quote such a value to have the
  string. ``true``/``false``, ``null``/``~``, decimal numbers, ``.inf``/``.nan`` and hex
  (``0x1F``, the same in both) are read as usual.

Other scalars follow YAML 1.1 as PyYAML reads it, except that ``1e-4`` (no dot) is a number,
and a scalar that looks like a number but is not one (``-e5``, ``2001-13-45``) stays a
string, so the field that reads it reports a type error instead of a crash.

Files are read by :func:`qpucm.inputs.read_bounded`: a regular file (a FIFO, a device or a
folder is refused), of at most :data:`MAX_FILE_BYTES` bytes, checked on the opened file.
"""

from __future__ import annotations

import re
from pathlib import Path as FsPath
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from qpucm.exceptions import ConfigError, quote
from qpucm.inputs import read_bounded

MAX_FILE_BYTES = 256 * 1024
"""Largest scenario text, bytes (long paths belong in a CSV file: ``path.type: csv``)."""
MAX_DEPTH = 32
"""Deepest nesting of lists and mappings (a scenario needs about 6)."""
MAX_NODES = 20_000
"""Most nodes (scalars, lists, mappings) in a document with its aliases expanded."""


class InputBoundError(yaml.YAMLError):
    """A document passes one of the bounds of this module."""


class AmbiguousInputError(yaml.YAMLError):
    """A document gives a key twice or a YAML 1.1-only scalar (the message says which)."""


_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_BOOL = "tag:yaml.org,2002:bool"
_LEADING_ZERO = re.compile(r"^[-+]?0[0-9_]+$")
_OCTAL_12 = re.compile(r"^[-+]?0o[0-7]+$")
_BINARY = re.compile(r"^[-+]?0b[01_]+$")


def yaml11_only(tag: str, value: str) -> str | None:
    """Why the plain scalar ``value`` (resolved to ``tag``) is refused, or None.

    Refused: the scalars that YAML 1.1 and YAML 1.2 read differently (see the module
    docstring)."""
    text = quote(value)
    if tag == _BOOL and value.lower() not in ("true", "false"):
        return (
            f"{text} is a YAML 1.1 boolean (a string in YAML 1.2); write true or false, or quote it"
        )
    if _LEADING_ZERO.match(value) and (tag == _INT or value.lstrip("+-0").isdigit()):
        return (
            f"{text} has a leading zero (octal in YAML 1.1, decimal in YAML 1.2); write the "
            "number without it, or quote it"
        )
    if _OCTAL_12.match(value) or _BINARY.match(value):
        return f"{text} is an octal or binary number; write it in decimal, or quote it"
    if tag in (_INT, _FLOAT) and ":" in value:
        return (
            f"{text} is a YAML 1.1 sexagesimal (base 60) number; write it in decimal, or quote it"
        )
    if tag in (_INT, _FLOAT) and "_" in value:
        return f"{text} has digit separators (_), which YAML 1.2 does not read; remove them"
    return None


def _line(node: Node) -> str:
    mark = node.start_mark
    return f"line {mark.line + 1}" if mark is not None else "?"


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

    def compose_scalar_node(self, anchor: Any) -> ScalarNode:  # type: ignore[override]
        event: Any = self.peek_event()  # a ScalarEvent: its tag, implicit and style
        plain = event.tag is None and event.implicit[0] and not event.style
        node: ScalarNode = super().compose_scalar_node(anchor)
        if plain:
            why = yaml11_only(node.tag, node.value)
            if why is not None and node.tag in (_INT, _FLOAT):
                try:  # a 1.1 number that does not convert (``0b_``) stays a plain string
                    yaml.SafeLoader.yaml_constructors[node.tag](self, node)
                except (ValueError, OverflowError, TypeError):
                    why = None
            if why is not None:
                raise AmbiguousInputError(f"{_line(node)}: {why}")
        return node

    def compose_mapping_node(self, anchor: Any) -> MappingNode:  # type: ignore[override]
        node: MappingNode = super().compose_mapping_node(anchor)
        seen: dict[Any, Node] = {}
        for key, _ in node.value:
            if not isinstance(key, ScalarNode) or key.tag == "tag:yaml.org,2002:merge":
                continue
            first = seen.setdefault(self._key_identity(key), key)
            if first is not key:
                a, b = first.start_mark, key.start_mark
                at = (
                    f"lines {a.line + 1} and {b.line + 1}"
                    if a.line != b.line
                    else f"line {a.line + 1}, columns {a.column + 1} and {b.column + 1}"
                )
                raise AmbiguousInputError(
                    f"key {quote(key.value)} is given twice ({at}); give each key once"
                )
        return node

    def _key_identity(self, key: ScalarNode) -> Any:
        """What ``key`` is as a Python dict key (``1``, ``1.0`` and ``true`` are one key)."""
        construct = yaml.SafeLoader.yaml_constructors.get(key.tag)
        if construct is not None and key.tag != "tag:yaml.org,2002:str":
            try:
                value = construct(self, key)
                hash(value)
                return value
            except (ValueError, OverflowError, TypeError, yaml.YAMLError):
                pass
        return key.value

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
    except AmbiguousInputError as err:
        raise ConfigError(where, str(err)) from None
    except yaml.YAMLError as err:
        raise ConfigError(where, f"is not valid YAML: {str(err).splitlines()[0]}") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml_file(path: FsPath, field: str = "") -> Any:
    """The value of a YAML file, read only if it is a regular file of at most
    :data:`MAX_FILE_BYTES` bytes of UTF-8 (``field``: what named the file, for messages)."""
    where = field or str(path)
    data = read_bounded(
        path, MAX_FILE_BYTES, field, "put long paths in a CSV file (path.type: csv)"
    )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(where, f"is not valid YAML: not UTF-8 ({err.reason})") from None
    return parse_yaml(text, where)
