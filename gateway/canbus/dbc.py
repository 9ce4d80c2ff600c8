"""The DBC databases: loading them, and the look-ups of a message's layout.

A config names one DBC file or several (:func:`load_dbcs` merges them; a message
name or frame id defined twice is an error naming both files). They load strictly,
as cantools does by default, unless the config says ``dbc_strict: false``: then
they load as cantools' non-strict mode does, and the check warns once with what
strict mode objects to. An output message strict mode objects to is an error in
both modes: quadvote must be able to send it.

Signal limits: a signal can physically carry the raw range of its bit width
(scaled); the DBC's ``[min|max]`` is the range receivers are promised. Encoding
stays inside both (see :mod:`gateway.canbus.codec`).

Multiplexed input messages are decoded as cantools decodes them: a value or a
validity in a multiplexed branch is taken from the frames whose multiplexer
selects it (:func:`mux_condition` says which) and left as it was by the others.

What a config asks of these databases is checked in :mod:`gateway.canbus.check`;
where a protected message's E2E header sits, in :mod:`gateway.canbus.e2e_profile`.
"""

from __future__ import annotations

import copy
import difflib
import logging
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Node, Signal

from gateway.errors import DbcError
from gateway.files.bounded import DBC_MAX_BYTES, check_regular
from gateway.files.config import GatewayConfig

#: payload lengths a CAN FD frame can have
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))


def frame_key(frame_id: int, extended: bool) -> int:
    """One int per (id, id type): extended ids get bit 31, so 0x100 std != 0x100 ext."""
    return frame_id | (0x80000000 if extended else 0)


def format_id(message: Message) -> str:
    return (
        f"0x{message.frame_id:08X}x" if message.is_extended_frame else f"0x{message.frame_id:03X}"
    )


def format_frame_id(frame_id: int) -> str:
    """A config ``frame_id`` as :func:`format_id` shows it (above 0x7FF: extended)."""
    return f"0x{frame_id:08X}x" if frame_id > 0x7FF else f"0x{frame_id:03X}"


# --------------------------------------------------------------------------- loading


def _strict_hint(reason: str) -> str:
    if "overlapping" in reason or "does not fit" in reason:
        return (
            " (strict loading, as cantools does by default; dbc_strict: false loads it as "
            "cantools' non-strict mode does, and check-config lists what strict mode objects to)"
        )
    return ""


def _line_of(path: Path, prefix: str) -> int | None:
    """The number of the first line of ``path`` that starts with ``prefix`` (spaces aside)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for n, line in enumerate(f, 1):
                if " ".join(line.split()).startswith(prefix):
                    return n
    except OSError:
        return None
    return None


_TOO_BIG = r"Standard frame id 0x([0-9A-Fa-f]+) is more than 11 bits in message (\S+?)\.?$"


def _explain(path: Path, reason: str, strict: bool) -> str:
    """What cantools refuses, said with the file's line and what to try (the two refusals
    public DBC files hit most: an 11-bit id too big, a value table of no message)."""
    big = re.search(_TOO_BIG, reason)
    if big:
        frame_id, name = int(big.group(1), 16), big.group(2)
        line = _line_of(path, f"BO_ {frame_id} {name}")
        where = f"line {line}: " if line else ""
        return (
            f"{where}message {name} has the 11-bit id 0x{frame_id:X}, which needs 29 bits: a DBC "
            f"marks an extended id by adding 0x80000000 to it (BO_ {frame_id | 0x80000000} "
            f"{name}: ...); correct the id, or remove the message if it is not used"
        )
    val = re.search(r"unused VAL_ entries in DBC:\s*(VAL_ (\d+) (\S+))", reason)
    if val:
        line = _line_of(path, val.group(1))
        where = f"line {line}: " if line else ""
        return (
            f"{where}{val.group(1)}: a value table for signal {val.group(3)} of message id "
            f"{val.group(2)}, which no BO_ defines (or which has no such signal); delete the "
            "line or correct its id (cantools refuses it in strict and non-strict loading)"
        )
    return reason + (_strict_hint(reason) if strict else "")


def load_dbc(path: str | Path, strict: bool = True) -> Database:
    """Load one DBC (or another cantools format); errors name the file and the reason."""
    p = Path(path)
    check_regular(p, DbcError, "DBC file", DBC_MAX_BYTES, missing=True)  # not /dev/zero, a FIFO ...
    fmt = "dbc" if p.suffix.lower() == ".dbc" else None
    # cantools logs overwritten duplicate ids as a warning; we report them ourselves
    log = logging.getLogger("cantools")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        db = cantools.database.load_file(str(p), database_format=fmt, strict=strict)
    except (cantools.database.Error, ValueError, KeyError, UnicodeDecodeError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        if reason.startswith('DBC: "') and reason.endswith('"'):  # cantools' wrapping
            reason = reason[6:-1]
        raise DbcError(f"{p}: cannot load the DBC: {_explain(p, reason, strict)}") from exc
    except OSError as exc:
        raise DbcError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    finally:
        log.setLevel(level)
    if not isinstance(db, Database):  # a diagnostics (CDD) file loads as another kind
        raise DbcError(f"{p}: not a CAN database (got {type(db).__module__}.{type(db).__name__})")
    return db


def load_dbcs(paths: Sequence[str | Path], strict: bool = True) -> Database:
    """Load every file and merge their messages into one database.

    A message name or a frame id (with its id type) in two files is an error naming
    both: the gateway must know which definition a frame on the bus follows.
    """
    if len(paths) == 1:
        return load_dbc(paths[0], strict)
    names: dict[str, Path] = {}
    ids: dict[int, tuple[str, Path]] = {}
    messages: list[Message] = []
    nodes: dict[str, Node] = {}
    for path in paths:
        p = Path(path)
        db = load_dbc(p, strict)
        for m in db.messages:
            if m.name in names and names[m.name] != p:
                raise DbcError(f"{p}: message {m.name} is also defined in {names[m.name]}")
            key = frame_key(m.frame_id, m.is_extended_frame)
            if key in ids and ids[key][1] != p:
                other, where = ids[key]
                raise DbcError(
                    f"{p}: message {m.name} has frame id {format_id(m)}, as has message "
                    f"{other} in {where}"
                )
            names.setdefault(m.name, p)
            ids.setdefault(key, (m.name, p))
            messages.append(m)
        for node in db.nodes:
            nodes.setdefault(node.name, node)
    return Database(messages=messages, nodes=list(nodes.values()), strict=strict)


def load_config_dbc(config: GatewayConfig) -> Database:
    """The config's DBC files, merged, loaded as ``dbc_strict`` says."""
    return load_dbcs(config.dbc_files, config.dbc_strict)


def strict_objections(db: Database) -> dict[str, str]:
    """What cantools' strict mode objects to, per message (the first problem of each):
    overlapping signals, a signal that does not fit its message."""
    out: dict[str, str] = {}
    for m in db.messages:
        out.update(strict_objections_of(m))
    return out


def strict_objections_of(message: Message) -> dict[str, str]:
    """``{name: objection}`` when cantools' strict mode objects to ``message``, else {}."""
    probe = copy.copy(message)  # refresh() replaces the codecs of the copy only
    try:
        probe.refresh(strict=True)
    except Exception as exc:  # cantools.database.Error, and anything else it raises
        return {message.name: " ".join(str(exc).split()).rstrip(".")}
    return {}


# --------------------------------------------------------------------------- limits


def raw_limits(sig: Signal) -> tuple[int, int]:
    """The raw integer range of the signal's bit width."""
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def width_limits(sig: Signal) -> tuple[float, float]:
    """The physical range the signal's bit width can carry (scale applied)."""
    if sig.is_float:
        big = 3.4e38 if sig.length == 32 else 1.7e308
        return -big, big
    lo, hi = raw_limits(sig)
    a = lo * sig.conversion.scale + sig.conversion.offset
    b = hi * sig.conversion.scale + sig.conversion.offset
    return (a, b) if a <= b else (b, a)


def physical_limits(sig: Signal) -> tuple[float, float]:
    """The range an encoded value must stay in: the bit width and the DBC's [min|max]."""
    lo, hi = width_limits(sig)
    if sig.minimum is not None:
        lo = max(lo, float(sig.minimum))
    if sig.maximum is not None:
        hi = min(hi, float(sig.maximum))
    return lo, hi


def is_integer_signal(sig: Signal) -> bool:
    return (not sig.is_float) and sig.conversion.scale == 1 and sig.conversion.offset == 0


# --------------------------------------------------------------------------- lookups


def suggest(name: str, candidates: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def find_message(db: Database, name: str) -> Message | None:
    try:
        return db.get_message_by_name(name)
    except KeyError:
        return None


def find_signal(message: Message, name: str) -> Signal | None:
    for sig in message.signals:
        if sig.name == name:
            return sig
    return None


def mux_condition(message: Message, sig: Signal) -> str | None:
    """Which multiplexer values select ``sig``: ``"S0 = 0 and S1 = 2"``, None when every
    frame of the message carries it. Several values of one multiplexer read ``8, 16 or 24``."""
    parts: list[str] = []
    current: Signal | None = sig
    while current is not None and current.multiplexer_ids:
        ids = [str(i) for i in current.multiplexer_ids]
        text = ids[0] if len(ids) == 1 else f"{', '.join(ids[:-1])} or {ids[-1]}"
        parts.append(f"{current.multiplexer_signal} = {text}")
        name = current.multiplexer_signal
        current = find_signal(message, name) if name is not None else None
    return " and ".join(reversed(parts)) if parts else None


def mux_chain(message: Message, sig: Signal) -> list[tuple[str, frozenset[int]]]:
    """The multiplexers that must select ``sig``, outermost last: (multiplexer, its values)."""
    out: list[tuple[str, frozenset[int]]] = []
    current: Signal | None = sig
    while current is not None and current.multiplexer_ids:
        name = current.multiplexer_signal
        if name is None:
            break
        out.append((name, frozenset(int(i) for i in current.multiplexer_ids)))
        current = find_signal(message, name)
    return out
