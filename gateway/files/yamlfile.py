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
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode

from gateway.errors import ConfigError

_MERGE_TAG = "tag:yaml.org,2002:merge"


class UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in the same mapping."""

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


def _written(node: Any, key: Any) -> str:
    """A key as its author wrote it (``true`` and ``1`` are one key once constructed)."""
    value = getattr(node, "value", None)
    return repr(value) if isinstance(value, str) else repr(key)


def read_yaml(path: str | Path, error: type[ConfigError] = ConfigError) -> Any:
    """Parse a YAML file; a missing file or a syntax error names the file and the line."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise error(f"{p}: cannot read: {exc.strerror or exc}") from exc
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
