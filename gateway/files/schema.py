"""Validated reading of nested mappings (parsed YAML) into frozen objects.

One mechanism serves the voter parameter file and the gateway config, so that
every bad key gets the same kind of one-line message: the file, the dotted key
path, what is wrong and the value found. Unknown keys are errors: a typo must
never silently fall back to a default.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping
from typing import Any

from gateway.errors import ConfigError

_MISSING = object()
#: a key shown as it is in a key path; any other (spaces, newlines, not a string) as repr
_PLAIN_KEY = re.compile(r"[^\s'\"\[\].]+")
#: the longest value shown in an error: a whole mis-pasted block is no help on one line
SHOWN_MAX = 120


def shown_value(value: Any) -> str:
    """``repr(value)``, cut to :data:`SHOWN_MAX` characters (always one line).

    Only the start of the value is ever rendered: a value of a billion items (an
    alias bomb, a huge list) costs no more than a short one.
    """
    parts: list[str] = []
    used = 0
    for piece in _repr_pieces(value, set()):
        parts.append(piece)
        used += len(piece)
        if used > SHOWN_MAX:
            break
    text = "".join(parts)
    return text if len(text) <= SHOWN_MAX else text[: SHOWN_MAX - 3] + "..."


def _repr_pieces(value: Any, active: set[int]) -> Iterator[str]:
    """``repr(value)`` in pieces, lazily, so that a caller can stop after the first few."""
    if isinstance(value, (list, tuple, dict)) and type(value) in (list, tuple, dict):
        if id(value) in active:  # a recursive value, as repr shows it
            yield "[...]" if isinstance(value, list) else "{...}" if isinstance(value, dict) \
                else "(...)"  # fmt: skip
            return
        active.add(id(value))
        try:
            if isinstance(value, dict):
                yield "{"
                for i, (k, v) in enumerate(value.items()):
                    yield ", " if i else ""
                    yield from _repr_pieces(k, active)
                    yield ": "
                    yield from _repr_pieces(v, active)
                yield "}"
            else:
                yield "[" if isinstance(value, list) else "("
                for i, item in enumerate(value):
                    yield ", " if i else ""
                    yield from _repr_pieces(item, active)
                yield "]" if isinstance(value, list) else ",)" if len(value) == 1 else ")"
        finally:
            active.discard(id(value))
        return
    if isinstance(value, str) and len(value) > 4 * SHOWN_MAX:
        value = value[: 4 * SHOWN_MAX]  # the rest is never shown (and the quote not closed)
        yield repr(value)[:-1]
        return
    try:
        yield repr(value)
    except ValueError:  # an integer of more digits than Python will print
        yield f"<a whole number of {value.bit_length():,} bits>"


class Section:
    """A mapping being read key by key; :meth:`done` refuses the keys left over."""

    def __init__(
        self,
        data: Any,
        path: str = "",
        source: str | None = None,
        error: type[ConfigError] = ConfigError,
    ) -> None:
        self.path = path
        self.source = source
        self.error = error
        if not isinstance(data, Mapping):
            raise self._err(path or "(top level)", "must be a mapping of keys", data)
        self.data = data
        self._seen: set[str] = set()

    # -- error formatting -------------------------------------------------
    def key_path(self, key: Any) -> str:
        shown = key if isinstance(key, str) and _PLAIN_KEY.fullmatch(key) else repr(key)
        return f"{self.path}.{shown}" if self.path else shown

    def _err(self, where: str, what: str, value: Any = _MISSING) -> ConfigError:
        prefix = f"{self.source}: " if self.source else ""
        shown = "" if value is _MISSING else f" (got {shown_value(value)})"
        return self.error(f"{prefix}{where}: {what}{shown}")

    def fail(self, key: str, what: str, value: Any = _MISSING) -> ConfigError:
        """An error about ``key`` of this section, for checks across keys."""
        return self._err(self.key_path(key), what, value)

    # -- raw access ---------------------------------------------------------
    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._seen.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self._err(self.key_path(key), "missing key")
            return default
        return self.data[key]

    # -- typed readers --------------------------------------------------------
    def section(self, key: str, default: Any = _MISSING) -> Section:
        value = self.raw(key, default)
        return Section(value, self.key_path(key), self.source, self.error)

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, "must be a number", value)
        raw = value
        try:
            value = float(value)
        except OverflowError:  # an integer beyond float range
            value = math.inf
        if not math.isfinite(value):
            raise self.fail(key, "must be finite", raw)
        if gt is not None and not value > gt:
            raise self.fail(key, f"must be greater than {gt:g}", raw)
        if ge is not None and not value >= ge:
            raise self.fail(key, f"must be at least {ge:g}", raw)
        if lt is not None and not value < lt:
            raise self.fail(key, f"must be less than {lt:g}", raw)
        if le is not None and not value <= le:
            raise self.fail(key, f"must be at most {le:g}", raw)
        return value

    def integer(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        ge: int | None = None,
        le: int | None = None,
    ) -> int:
        value = self.raw(key, default)
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, "must be a whole number", value)
        if ge is not None and value < ge:
            raise self.fail(key, f"must be at least {ge}", value)
        if le is not None and value > le:
            raise self.fail(key, f"must be at most {le}", value)
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.fail(key, "must be true or false", value)
        return value

    def string(
        self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None
    ) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value:
            raise self.fail(key, "must be a non-empty string", value)
        if choices is not None and value not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}", value)
        return value

    def listing(self, key: str, default: Any = _MISSING) -> list[Any]:
        value = self.raw(key, default)
        if not isinstance(value, list):
            raise self.fail(key, "must be a list", value)
        return value

    def done(self) -> None:
        """Refuse any key that no reader asked for."""
        unknown = [k for k in self.data if k not in self._seen]
        if unknown:
            key = unknown[0]
            raise self._err(self.key_path(key), "unknown key", self.data[key])
