"""Reading YAML files at the edge, with one-line errors naming the file and line.

Two things plain ``yaml.safe_load`` lets through are refused here, because
each would make a config mean something other than what its author reads:

- bytes that are not UTF-8 (a file saved as Latin-1 or UTF-16): the error
  names the line, the column and the byte, instead of a ``UnicodeDecodeError``
  traceback. A UTF-8 byte order mark is accepted and dropped.
- a key given twice in one mapping, at any depth (two ``variables:`` blocks,
  a sensor with two ``value:`` keys): YAML 1.1 loaders keep the last one
  silently, so a whole block could vanish unnoticed. The error names the key
  and both lines. Keys merged in with ``<<: *anchor`` may still be overridden,
  as YAML intends.

And the work a file can cost is bounded, so that no file makes ``check-config``
(or a reload) hang or swallow the memory: only a regular file of at most
:data:`~gateway.files.bounded.YAML_MAX_BYTES` is read (not ``/dev/zero``, not a
FIFO); at most :data:`MAX_ALIASES` aliases (``*name``) and :data:`MAX_DEPTH` levels
of nesting; and the document, with every alias expanded, at most :data:`MAX_NODES`
nodes. A "billion laughs" file (nine levels of nine aliases each: 387 million
nodes expanded from a few hundred bytes) is refused as it is read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError
from yaml.events import AliasEvent
from yaml.nodes import CollectionNode, MappingNode, Node

from gateway.errors import ConfigError
from gateway.files.bounded import YAML_MAX_BYTES, read_bounded

_MERGE_TAG = "tag:yaml.org,2002:merge"
#: the most aliases (``*name``) one file may use
MAX_ALIASES = 1000
#: the deepest nesting of mappings and lists
MAX_DEPTH = 64
#: the most nodes of a document with its aliases expanded
MAX_NODES = 1_000_000


class UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in the same mapping, and a
    document beyond :data:`MAX_ALIASES`, :data:`MAX_DEPTH` or :data:`MAX_NODES`."""

    _aliases = 0
    _depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        if self.check_event(AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise ComposerError(
                    None, None, f"more than {MAX_ALIASES} aliases", self.peek_event().start_mark
                )
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise ComposerError(
                    None,
                    None,
                    f"nested more than {MAX_DEPTH} levels deep",
                    self.peek_event().start_mark,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_node(self) -> Node | None:
        node = super().get_single_node()
        if node is not None:
            expanded = _expanded_size(node, MAX_NODES)
            if expanded > MAX_NODES:
                raise ComposerError(
                    None,
                    None,
                    f"more than {MAX_NODES:,} values with its aliases expanded (an alias bomb?)",
                    None,
                )
        return node

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, MappingNode):
            first: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    earlier = first.get(key)
                except TypeError:
                    continue  # unhashable: the base class reports it
                if earlier is not None:
                    text = _written(key_node, key)
                    same = "" if earlier[1] == text else f" as {earlier[1]}"
                    raise ConstructorError(
                        None,
                        None,
                        f"duplicate key {text} (first given{same} at line {earlier[0].line + 1})",
                        key_node.start_mark,
                    )
                first[key] = (key_node.start_mark, _written(key_node, key))
        return super().construct_mapping(node, deep=deep)


def _expanded_size(root: Node, limit: int) -> int:
    """The nodes of ``root`` with every alias expanded (an alias counts its whole node
    again), counted once per distinct node, stopping early past ``limit``."""
    size: dict[int, int] = {}
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if not isinstance(node, CollectionNode):
            size[key] = 1
            continue
        children = [n for pair in node.value for n in pair] if isinstance(
            node, MappingNode) else list(node.value)  # fmt: skip
        if done:
            total = 1 + sum(size.get(id(c), 1) for c in children)  # in progress: a cycle
            size[key] = total
            if total > limit:
                return total
            continue
        if key in size:
            continue
        size[key] = 1  # a recursive alias back to it counts once
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in size)
    return size[id(root)]


def _written(node: Any, key: Any) -> str:
    """A key as its author wrote it (``true`` and ``1`` are one key once constructed)."""
    value = getattr(node, "value", None)
    return repr(value) if isinstance(value, str) else repr(key)


def read_yaml(path: str | Path, error: type[ConfigError] = ConfigError) -> Any:
    """Parse a YAML file; a missing file or a syntax error names the file and the line."""
    p = Path(path)
    data = read_bounded(p, YAML_MAX_BYTES, error, "YAML file")
    return parse_yaml(decode_utf8(data, str(p), error), str(p), error)


def decode_utf8(data: bytes, source: str, error: type[ConfigError] = ConfigError) -> str:
    """``data`` as UTF-8 text (a leading byte order mark dropped), or a one-line error."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(bad_utf8(data, exc, source)) from None


def bad_utf8(data: bytes, exc: UnicodeDecodeError, source: str) -> str:
    """The one-line message for the first byte of ``data`` that is not UTF-8.

    ``file:3: not UTF-8 text: byte 0xe9 at column 10 (offset 14) ...``, or, for a
    file that starts with a UTF-16 byte order mark, says so.
    """
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return f"{source}: not UTF-8 text: it is UTF-16 (byte order mark); save it as UTF-8"
    start = exc.start
    line = data.count(b"\n", 0, start) + 1
    column = start - (data.rfind(b"\n", 0, start) + 1) + 1
    return (
        f"{source}:{line}: not UTF-8 text: byte {data[start]:#04x} at column {column} "
        f"(offset {start}, {exc.reason}); save the file as UTF-8"
    )


def parse_yaml(text: str, source: str, error: type[ConfigError] = ConfigError) -> Any:
    """Parse YAML text (``source`` names it in errors)."""
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)  # a SafeLoader
    except yaml.YAMLError as exc:
        raise error(f"{source}{_where(exc, text)}: invalid YAML: {_problem(exc)}") from exc
    except RecursionError:
        raise error(f"{source}: invalid YAML: nested too deeply") from None


def _where(exc: yaml.YAMLError, text: str) -> str:
    mark = getattr(exc, "problem_mark", None)
    if mark is not None:
        return f":{mark.line + 1}"
    position = getattr(exc, "position", None)  # a ReaderError: a character YAML refuses
    if isinstance(position, int):
        return f":{text.count(chr(10), 0, position) + 1}"
    return ""


def _problem(exc: yaml.YAMLError) -> str:
    problem = getattr(exc, "problem", None)
    if problem:
        return str(problem)
    lines = str(exc).splitlines()
    return lines[0] if lines else type(exc).__name__
