"""The kinds of value more than one config section reads.

DBC-style names (a message, a signal, a variable), frame ids, paths relative to the
config file, and timeouts of at least one cycle: the bus, status, variable, output,
E2E and reset sections all read them, so they are checked here, once.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from gateway.files.schema import Section

NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")


def optional_path(s: Section, key: str, base: Path) -> Path | None:
    return None if s.raw(key, None) is None else _path(s, key, base)


def _path(s: Section, key: str, base: Path) -> Path:
    return resolve(s.string(key), base)


def resolve(value: str, base: Path) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def optional_frame_id(s: Section) -> int | None:
    """``frame_id``: the message's id (above 0x7FF: an extended id), None when not given."""
    if s.raw("frame_id", None) is None:
        return None
    return s.integer("frame_id", ge=0, le=0x1FFFFFFF)


def dbc_name(s: Section, key: str, default: Any = None) -> str:
    """A DBC-style name (message, signal, variable): no spaces, no odd characters."""
    value = s.string(key) if default is None else s.string(key, default)
    if not NAME_RE.match(value):
        raise s.fail(key, "must be a name of letters, digits and _ (as in a DBC)", value)
    return value


def check_timeout(s: Section, key: str, timeout: float, rate: float) -> None:
    period = 1.0 / rate
    if timeout < period * (1 - 1e-9):
        raise s.fail(key, f"must be at least one cycle ({period:g} s at rate_hz {rate:g})", timeout)
