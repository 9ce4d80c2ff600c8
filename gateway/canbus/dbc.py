"""The DBC databases and the checks of a :class:`GatewayConfig` against them.

A config names one DBC file or several (:func:`load_dbcs` merges them; a message
name or frame id defined twice is an error naming both files). They load strictly,
as cantools does by default, unless the config says ``dbc_strict: false``: then
they load as cantools' non-strict mode does, and the check warns once with what
strict mode objects to. An output message strict mode objects to is an error in
both modes: quadvote must be able to send it.

``quadvote check-config`` and :class:`gateway.core.pipeline.Pipeline` share these
checks, so the loop never starts on a config that names a missing signal or a
signal too narrow for the values it must carry. :func:`check` collects every
problem (the CLI shows them all); :func:`require_valid` raises the first error.
The checks come in four groups: each variable's sensors (values, validities,
timeouts), its output message, the status message, then the frame ids of all.

Signal limits: a signal can physically carry the raw range of its bit width
(scaled); the DBC's ``[min|max]`` is the range receivers are promised. Encoding
stays inside both (see :mod:`gateway.canbus.codec`); a value signal whose bit width
cannot hold the voter's range limits is an error, one whose ``[min|max]`` does
not cover them is a warning.

Multiplexed input messages are decoded as cantools decodes them: a value or a
validity in a multiplexed branch is taken from the frames whose multiplexer
selects it (:func:`mux_condition` says which) and left as it was by the others.
"""

from __future__ import annotations

import copy
import difflib
import logging
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Node, Signal

from gateway.canbus.e2e import E2E_PAGE_FIELDS, E2EProfile, page_of, page_signal
from gateway.errors import DbcError
from gateway.files.config import (
    E2EConfig,
    GatewayConfig,
    OutputSignal,
    SensorConfig,
    SignalRef,
    StatusConfig,
    VariableConfig,
)

#: payload lengths a CAN FD frame can have
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
#: a timeout longer than this many cycles delays the detection of a dead sensor
TIMEOUT_WARN_CYCLES = 10
#: words in a value-table name that mean a bad value, and words that mean a good one
_BAD_WORDS = re.compile(
    r"invalid|fault|error|err\b|fail|bad|not|init|sna|unavail|implaus|defect|no_", re.I
)
_GOOD_WORDS = re.compile(r"valid|\bok\b|good|normal|plausible", re.I)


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


def load_dbc(path: str | Path, strict: bool = True) -> Database:
    """Load one DBC (or another cantools format); errors name the file and the reason."""
    p = Path(path)
    if not p.is_file():
        raise DbcError(f"{p}: no such DBC file")
    fmt = "dbc" if p.suffix.lower() == ".dbc" else None
    # cantools logs overwritten duplicate ids as a warning; we report them ourselves
    log = logging.getLogger("cantools")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        db = cantools.database.load_file(str(p), database_format=fmt, strict=strict)
    except (cantools.database.Error, ValueError, KeyError, UnicodeDecodeError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        hint = _strict_hint(reason) if strict else ""
        raise DbcError(f"{p}: cannot load the DBC: {reason}{hint}") from exc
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


def _suggest(name: str, candidates: Iterable[str]) -> str:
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


def _byte_of(sig: Signal, length: int = 8) -> int | None:
    """The byte whose low ``length`` bits the signal is exactly (either byte order), else
    None: an 8-bit signal filling a byte, or a 4-bit one its low nibble."""
    if sig.length != length:
        return None
    # the start bit is the LSB (Intel) or the MSB (Motorola) of the signal
    start_bit = 0 if sig.byte_order == "little_endian" else length - 1
    return sig.start // 8 if sig.start % 8 == start_bit else None


def e2e_profile(spec: E2EConfig, msg: Message) -> tuple[E2EProfile | None, list[tuple[str, str]]]:
    """The codec's profile for ``msg`` protected as ``spec``, or the problems (key, text).

    The header must sit where AUTOSAR puts it: the CRC an 8-bit signal filling one
    byte (byte 0 in profile 2), the counter the low nibble of the next byte. For
    the alive counter alone (profile 0) the counter is any unsigned 2..8-bit signal.
    """
    problems: list[tuple[str, str]] = []
    counter = find_signal(msg, spec.counter)
    if counter is None:
        names = [s.name for s in msg.signals]
        problems.append(
            (
                f"{spec.key}",
                f"counter signal {spec.counter!r} is not in message {msg.name}"
                f"{_suggest(spec.counter, names)}",
            )
        )
        return None, problems
    if not is_integer_signal(counter) or counter.is_signed:
        problems.append((spec.key, f"counter signal {counter.name} must be an unsigned integer"))
        return None, problems
    if spec.profile == 0:
        profile = E2EProfile(
            profile=0, max_delta_counter=spec.max_delta_counter, counter_bits=counter.length
        )
    else:
        assert spec.crc is not None
        crc = find_signal(msg, spec.crc)
        if crc is None:
            names = [s.name for s in msg.signals]
            problems.append(
                (
                    spec.key,
                    f"CRC signal {spec.crc!r} is not in message {msg.name}"
                    f"{_suggest(spec.crc, names)}",
                )
            )
            return None, problems
        offset = _byte_of(crc)
        if offset is None or crc.is_signed or not is_integer_signal(crc):
            problems.append(
                (
                    spec.key,
                    f"CRC signal {crc.name} must be an unsigned 8-bit signal filling one byte",
                )
            )
            return None, problems
        if _byte_of(counter, 4) != offset + 1:
            problems.append(
                (
                    spec.key,
                    f"counter signal {counter.name} must be the 4 low bits of byte "
                    f"{offset + 1}, the byte after the CRC (E2E profile {spec.profile})",
                )
            )
            return None, problems
        data_id = msg.frame_id if spec.data_id is None else spec.data_id
        if data_id > 0xFFFF:
            problems.append(
                (
                    spec.key,
                    f"the frame id {msg.frame_id:#x} does not fit a 16-bit Data ID: set data_id",
                )
            )
            return None, problems
        profile = E2EProfile(
            profile=spec.profile,
            offset=offset,
            data_id=data_id,
            data_id_mode=spec.data_id_mode,
            data_id_list=spec.data_id_list or bytes(16),
            max_delta_counter=spec.max_delta_counter,
        )
    problems += [(spec.key, text) for text in profile.problems(msg.length)]
    return (None if problems else profile), problems


@dataclass(frozen=True)
class Problem:
    key: str
    text: str

    def __str__(self) -> str:
        return f"{self.key}: {self.text}" if self.key else self.text


@dataclass
class Report:
    """Every error and warning of a config against its DBC."""

    source: str
    errors: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)

    def error(self, key: str, text: str) -> None:
        """Record an error once (an inherited Reset source is checked for every variable)."""
        if Problem(key, text) not in self.errors:
            self.errors.append(Problem(key, text))

    def warn(self, key: str, text: str) -> None:
        if Problem(key, text) not in self.warnings:
            self.warnings.append(Problem(key, text))

    def line(self, p: Problem) -> str:
        return f"{self.source}: {p}"

    def raise_first(self) -> None:
        if self.errors:
            extra = f" (and {len(self.errors) - 1} more)" if len(self.errors) > 1 else ""
            raise DbcError(self.line(self.errors[0]) + extra)


@dataclass
class _Use:
    """A signal a variable's sensors read, for the check of signals used twice."""

    key: str  # config key path (variables[0].sensors[1].value)
    role: str  # value or validity
    shared: bool  # a validity the config shares on purpose


class _Checker:
    def __init__(self, config: GatewayConfig, db: Database) -> None:
        self.config = config
        self.db = db
        self.report = Report(config.source)
        self.names = [m.name for m in db.messages]
        self.files = ", ".join(p.name for p in config.dbc_files)
        self.objections = strict_objections(db) if not config.dbc_strict else {}
        self.inputs: dict[int, tuple[str, str]] = {}  # frame key -> (message, config key)
        self.outputs: dict[int, tuple[str, str]] = {}
        self._unprotected: set[str] = set()  # Reset sources already reported unprotected

    # -- lookups ---------------------------------------------------------------------
    def message(
        self,
        key: str,
        name: str,
        output: bool = False,
        ours: bool = False,
        multiplexed: bool = False,
    ) -> Message | None:
        """The message, or an error; ``ours``: a message ``quadvote dbc`` can generate;
        ``multiplexed``: an output that may be (the E2E status frame's pages)."""
        msg = find_message(self.db, name)
        if msg is None:
            text = f"message {name!r} is not in {self.files}{_suggest(name, self.names)}"
            if ours:
                text += (
                    f"; quadvote dbc -c {self.config.source} -o FILE.dbc writes it, then add "
                    f"FILE.dbc to dbc"
                )
            self.report.error(key, text)
            return None
        if msg.is_container:
            self.report.error(key, f"message {name!r} is a container message (not supported)")
            return None
        if output and msg.is_multiplexed() and not multiplexed:
            self.report.error(
                key, f"message {name!r} is multiplexed: quadvote sends plain messages only"
            )
            return None
        if output and msg.name in self.objections:
            self.report.error(
                key,
                f"message {name!r} is sent by quadvote, but {self.objections[msg.name]} "
                f"(only input messages may be loaded leniently)",
            )
            return None
        self.frame_length(key, msg)
        return msg

    def frame_length(self, key: str, msg: Message) -> None:
        fd = self.config.bus.fd
        if (msg.length > 8 or msg.is_fd) and not fd:
            self.report.error(
                key,
                f"message {msg.name} ({msg.length} bytes{', CAN FD' if msg.is_fd else ''}) "
                f"needs a CAN FD bus (bus.fd: true)",
            )
        elif fd and msg.length not in FD_LENGTHS:
            self.report.error(key, f"message {msg.name}: {msg.length} bytes is not a CAN FD length")

    def elsewhere(self, name: str, skip: Message) -> list[Message]:
        return [m for m in self.db.messages if m is not skip and find_signal(m, name)]

    def signal(self, key: str, msg: Message | None, name: str, hint: str = "") -> Signal | None:
        """The signal, or an error that says where it is when it is in another message;
        ``hint`` is what the config could write instead (``{other}``: that message)."""
        if msg is None:
            return None
        sig = find_signal(msg, name)
        if sig is None:
            names = [s.name for s in msg.signals]
            text = f"signal {name!r} is not in message {msg.name}"
            others = self.elsewhere(name, msg)
            if others:
                where = ", ".join(f"{m.name} ({format_id(m)})" for m in others)
                text += f"; it is in {where}"
                if hint:
                    text += f": {hint.format(other=others[0].name, name=name)}"
            else:
                text += _suggest(name, names)
            self.report.error(key, text)
        return sig

    def note_input(self, msg: Message, key: str) -> None:
        self.inputs.setdefault(frame_key(msg.frame_id, msg.is_extended_frame), (msg.name, key))

    # -- sensors ---------------------------------------------------------------------
    def sensor_checks(self, var: VariableConfig) -> None:
        """Each lane's value and validity signals, their timeouts, and signals used twice."""
        uses: dict[tuple[str, str], list[_Use]] = {}
        for i, sensor in enumerate(var.sensors):
            k = sensor.key
            msg = self.message(f"{k}.message", sensor.message)
            vsig = self.signal(f"{k}.value", msg, sensor.value, "write message: {other}")
            if msg is None:
                continue
            self.note_input(msg, k)
            if sensor.e2e is not None:
                self.e2e(sensor.e2e, msg)
            self.timeouts(k, i, msg, sensor.timeout_s, "lane")
            if vsig is not None:
                p = var.params
                self.value_signal(f"{k}.value", vsig, p.range.lower, p.range.upper, var.name)
                uses.setdefault((msg.name, vsig.name), []).append(
                    _Use(f"{k}.value", "value", False)
                )
            qsig = self.validity_signal(sensor, msg, i)
            if qsig is not None and sensor.validity is not None:
                key = (sensor.validity.message, qsig.name)
                uses.setdefault(key, []).append(
                    _Use(sensor.validity.key, "validity", sensor.validity.shared)
                )
        self.used_twice(uses)
        self.reset_sources(var.reset)

    def validity_signal(self, sensor: SensorConfig, vmsg: Message, lane: int) -> Signal | None:
        ref = sensor.validity
        if ref is None:
            return None
        if ref.mapping:
            msg = self.message(f"{ref.key}.message", ref.message)
            qsig = self.signal(f"{ref.key}.signal", msg, ref.signal)
            if msg is None:
                return None
            if msg is not vmsg:
                self.note_input(msg, ref.key)
                self.timeouts(ref.key, lane, msg, sensor.timeout_s, "validity of lane")
        else:
            hint = "write validity: {{message: {other}, signal: {name}}}"
            qsig = self.signal(ref.key, vmsg, ref.signal, hint)
        if qsig is None:
            return None
        key = ref.key if not ref.mapping else f"{ref.key}.signal"
        if not is_integer_signal(qsig):
            self.report.error(
                key,
                f"signal {qsig.name} must be an unscaled integer (valid_values compares its "
                f"raw value)",
            )
            return qsig
        lo, hi = physical_limits(qsig)
        bad = [v for v in sensor.valid_values if not lo <= v <= hi]
        if bad:
            self.report.error(
                f"{sensor.key}.valid_values",
                f"signal {qsig.name} ({lo:g}..{hi:g}) can never be {bad[0]}",
            )
        elif qsig.length > 1 and sensor.valid_values == (1,) and not qsig.choices:
            self.report.warn(
                key,
                f"signal {qsig.name} has {qsig.length} bits; only 1 means valid "
                f"(set valid_values to change that)",
            )
        self.polarity(sensor, qsig, key)
        return qsig

    def polarity(self, sensor: SensorConfig, qsig: Signal, key: str) -> None:
        """A value table that calls a valid value bad (or leaves a good one out) is a warning."""
        if not qsig.choices:
            return
        for raw, label in qsig.choices.items():
            name = str(label)
            ok = int(raw) in sensor.valid_values
            if ok and _BAD_WORDS.search(name):
                why = f"counts {int(raw)} ({name!r}) as valid"
            elif not ok and _GOOD_WORDS.search(name) and not _BAD_WORDS.search(name):
                why = f"counts {int(raw)} ({name!r}) as invalid"
            else:
                continue
            self.report.warn(
                key,
                f"valid_values {list(sensor.valid_values)} {why} in signal {qsig.name}'s value "
                f"table: valid_values lists the raw values that mean valid; is the polarity right?",
            )
            return

    def timeouts(self, key: str, lane: int, msg: Message, timeout: float, what: str) -> None:
        """``what``: "lane" for the value's message, else the message of a lane's validity."""
        cycle = msg.cycle_time
        if cycle and cycle / 1000.0 > timeout:
            subject = f"lane {lane + 1}" if what == "lane" else f"the validity of lane {lane + 1}"
            self.report.warn(
                f"{key}.timeout_s" if what == "lane" else key,
                f"{msg.name} is sent every {cycle} ms (GenMsgCycleTime) but times out "
                f"after {timeout * 1000:g} ms: {subject} will be invalid between frames",
            )
        if what == "lane" and timeout > TIMEOUT_WARN_CYCLES * self.config.period_s * (1 + 1e-9):
            self.report.warn(
                f"{key}.timeout_s",
                f"{timeout:g} s is more than {TIMEOUT_WARN_CYCLES} cycles: "
                f"a dead sensor is voted on its last value that long",
            )

    def used_twice(self, uses: dict[tuple[str, str], list[_Use]]) -> None:
        """A signal read by two lanes is a mistake, unless it is a validity shared on purpose."""
        for (message, signal), found in uses.items():
            if len(found) < 2:
                if found[0].shared:
                    self.report.warn(
                        found[0].key,
                        f"shared: true, but no other lane of this variable reads "
                        f"{message}.{signal}",
                    )
                continue
            first = found[0]
            for use in found[1:]:
                if use.role == first.role == "validity" and use.shared and first.shared:
                    continue
                text = f"signal {message}.{signal} is also {first.key}"
                if use.role == first.role == "validity":
                    text += (
                        f"; if one signal serves several lanes, say so in each: "
                        f"validity: {{message: {message}, signal: {signal}, shared: true}}"
                    )
                self.report.error(use.key, text)

    def value_signal(self, key: str, sig: Signal, lower: float, upper: float, var: str) -> None:
        wlo, whi = width_limits(sig)
        if lower < wlo or upper > whi:
            self.report.error(
                key,
                f"signal {sig.name} can carry {wlo:g}..{whi:g} only; the voter's range limits "
                f"of {var} are {lower:g}..{upper:g}",
            )
            return
        lo, hi = physical_limits(sig)
        if lower < lo or upper > hi:
            self.report.warn(
                key,
                f"signal {sig.name} is specified [{lo:g}|{hi:g}] in the DBC, narrower than the "
                f"voter's range limits {lower:g}..{upper:g}",
            )
        if sig.length == 1:
            self.report.warn(key, f"signal {sig.name} is a single bit: is it really the value?")

    def reset_sources(self, refs: Sequence[SignalRef]) -> None:
        for ref in refs:
            msg = self.message(f"{ref.key}.message", ref.message, ours=True)
            sig = self.signal(f"{ref.key}.signal", msg, ref.signal)
            if msg is None:
                continue
            self.note_input(msg, ref.key)
            self.frame_id(f"{ref.key}.frame_id", msg, ref.frame_id)
            if sig is not None and not is_integer_signal(sig):
                self.report.error(f"{ref.key}.signal", f"signal {sig.name} must be an integer")
            if ref.e2e is not None:
                self.e2e(ref.e2e, msg)
            elif uses_e2e(self.config) and ref.key not in self._unprotected:
                self._unprotected.add(ref.key)
                self.report.error(
                    ref.key,
                    f"the Reset source {msg.name} is not E2E-protected while inputs are: "
                    "every Reset from it would be refused (give it e2e:)",
                )

    def e2e(self, spec: E2EConfig, msg: Message) -> None:
        for key, text in e2e_profile(spec, msg)[1]:
            self.report.error(key, text)

    def reset_conditions(self) -> None:
        """``reset_policy.allow_when``: integer signals of input frames, values they can take."""
        for cond in self.config.reset_policy.allow_when:
            msg = self.message(f"{cond.key}.message", cond.message)
            sig = self.signal(f"{cond.key}.signal", msg, cond.signal)
            if msg is None:
                continue
            self.note_input(msg, cond.key)
            if sig is None:
                continue
            if not is_integer_signal(sig):
                self.report.error(f"{cond.key}.signal", f"signal {sig.name} must be an integer")
                continue
            lo, hi = physical_limits(sig)
            bad = [v for v in sorted(cond.values) if not lo <= v <= hi]
            if bad:
                text = f"signal {sig.name} ({lo:g}..{hi:g}) can never be {bad[0]}"
                self.report.error(f"{cond.key}.values", text)

    # -- outputs ---------------------------------------------------------------------
    def frame_id(self, key: str, msg: Message, want: int | None) -> None:
        if want is None:
            return
        if frame_key(msg.frame_id, msg.is_extended_frame) != frame_key(want, want > 0x7FF):
            self.report.error(
                key,
                f"message {msg.name} is {format_id(msg)} in the DBC, not {format_frame_id(want)} "
                f"(regenerate it with quadvote dbc, or correct frame_id)",
            )

    def output_slot(self, key: str, msg: Message) -> None:
        slot = frame_key(msg.frame_id, msg.is_extended_frame)
        if slot in self.outputs:
            self.report.error(
                key,
                f"{msg.name} ({format_id(msg)}) is already the output of {self.outputs[slot][1]}",
            )
        self.outputs[slot] = (msg.name, key)

    def sent_message(
        self, key: str, name: str, frame_id: int | None, multiplexed: bool = False
    ) -> Message | None:
        """A message quadvote sends (an output or the status): found, plain (but the E2E
        status frame), of the id the config expects, and no other output's."""
        msg = self.message(f"{key}.message", name, output=True, ours=True, multiplexed=multiplexed)
        if msg is not None:
            self.frame_id(f"{key}.frame_id", msg, frame_id)
            self.output_slot(f"{key}.message", msg)
        return msg

    def output_checks(self, var: VariableConfig) -> None:
        """The variable's output message: every role's signal fits what it must carry."""
        out = var.output
        msg = self.sent_message(out.key, out.message, out.frame_id)
        if msg is None:
            return
        mapped: dict[str, str] = {}
        p = var.params
        for spec in out.signals:
            sig = self.output_signal(msg, spec, p.range.lower, p.range.upper)
            if sig is None:
                continue
            if sig.name in mapped:
                self.report.error(spec.key, f"signal {sig.name} is also {mapped[sig.name]}")
            mapped[sig.name] = spec.key
        if out.e2e is not None:  # the header is the protector's
            self.e2e(out.e2e, msg)
            mapped.update({n: out.e2e.key for n in (out.e2e.crc, out.e2e.counter) if n})
        self.unmapped(f"{out.key}.message", msg, set(mapped))
        period = self.config.period_s
        if msg.cycle_time and abs(msg.cycle_time - 1000.0 * period) > 0.5:
            self.report.warn(
                f"{out.key}.message",
                f"{msg.name} has GenMsgCycleTime {msg.cycle_time} ms but is sent every "
                f"{1000 * period:g} ms (rate_hz {self.config.rate_hz:g})",
            )

    def integer_signal(self, key: str, sig: Signal, lo: int, hi: int, what: str) -> bool:
        if not is_integer_signal(sig):
            self.report.error(key, f"signal {sig.name} must be an unscaled integer for {what}")
            return False
        plo, phi = physical_limits(sig)
        if lo < plo or hi > phi:
            self.report.error(
                key, f"signal {sig.name} ({plo:g}..{phi:g}) cannot hold {what} ({lo}..{hi})"
            )
            return False
        return True

    def output_signal(
        self, msg: Message, spec: OutputSignal, lower: float, upper: float
    ) -> Signal | None:
        sig = find_signal(msg, spec.name)
        if sig is None:
            if spec.required or spec.explicit:
                names = [s.name for s in msg.signals]
                self.report.error(
                    spec.key,
                    f"signal {spec.name!r} is not in message {msg.name}"
                    f"{_suggest(spec.name, names)}",
                )
            return None
        if sig.is_float:
            self.report.error(
                spec.key, f"signal {sig.name} is an IEEE float; outputs must be scaled integers"
            )
        elif spec.role in ("voted", "faded"):
            # the voted value starts at 0.0 before the first valid sample
            need_lo, need_hi = min(lower, 0.0), max(upper, 0.0)
            wlo, whi = width_limits(sig)
            plo, phi = physical_limits(sig)
            if need_lo < wlo or need_hi > whi:
                self.report.error(
                    spec.key,
                    f"signal {sig.name} can carry {wlo:g}..{whi:g} only; the {spec.role} value "
                    f"spans {need_lo:g}..{need_hi:g}",
                )
            elif need_lo < plo or need_hi > phi:
                self.report.warn(
                    spec.key,
                    f"signal {sig.name} is specified [{plo:g}|{phi:g}], narrower than the "
                    f"{spec.role} value ({need_lo:g}..{need_hi:g}): values are clamped",
                )
        elif spec.role == "quality":
            self.integer_signal(spec.key, sig, 0, 4, "the quality")
        elif spec.role == "counter":
            if not is_integer_signal(sig) or sig.is_signed:
                self.report.error(
                    spec.key, f"signal {sig.name} must be an unsigned integer counter"
                )
        elif not (sig.length == 1 and is_integer_signal(sig) and not sig.is_signed):
            self.report.error(
                spec.key, f"signal {sig.name} must be a 1-bit unsigned signal for {spec.role}"
            )
        return sig

    def unmapped(self, key: str, msg: Message, mapped: set[str]) -> None:
        rest = [s.name for s in msg.signals if s.name not in mapped]
        if rest:
            self.report.warn(
                key,
                f"signals of {msg.name} not filled by quadvote (sent as 0 or their "
                f"initial value): {', '.join(rest)}",
            )

    # -- status ----------------------------------------------------------------------
    def status_checks(self) -> None:
        """The status messages: at least one status signal each, each an unsigned integer."""
        for st in self.config.status_messages:
            self._status_check(st)

    def _status_check(self, st: StatusConfig) -> None:
        msg = self.sent_message(st.key, st.message, st.frame_id)
        if msg is None:
            return
        mapped: dict[str, str] = {}
        for spec in st.signals:
            sig = find_signal(msg, spec.name)
            if sig is None:
                if spec.explicit:
                    self.signal(spec.key, msg, spec.name)
                continue
            if not is_integer_signal(sig) or sig.is_signed:
                self.report.error(spec.key, f"signal {sig.name} must be an unsigned integer")
            if sig.name in mapped:
                self.report.error(
                    spec.key, f"signal {sig.name} is also {mapped[sig.name]}: one role a signal"
                )
            mapped[sig.name] = spec.key
        if not mapped:
            self.report.error(
                f"{st.key}.message", f"message {msg.name} has none of the status signals"
            )
        self.unmapped(f"{st.key}.message", msg, set(mapped))

    def e2e_status_checks(self) -> None:
        """The E2E status frame: for every protected sensor a page of unsigned integer
        signals, multiplexed by ``<prefix>_E2EPage`` (the layout ``quadvote dbc`` writes;
        docs/e2e.md)."""
        cfg = self.config.e2e_status
        if cfg is None or (not cfg.explicit and find_message(self.db, cfg.message) is None):
            return  # none, or the default and the DBC has none: not sent
        msg = self.sent_message(cfg.key, cfg.message, cfg.frame_id, multiplexed=True)
        if msg is None:
            return
        mux = self.signal(f"{cfg.key}.prefix", msg, f"{cfg.prefix}_E2EPage")
        if mux is None:
            return
        pages = [
            (v, lane, var.name)
            for v, var in enumerate(self.config.variables)
            for lane, sensor in enumerate(var.sensors)
            if sensor.e2e is not None
        ]
        top = page_of(pages[-1][0], pages[-1][1])
        if not mux.is_multiplexer or not is_integer_signal(mux) or (1 << mux.length) <= top:
            self.report.error(
                f"{cfg.key}.prefix",
                f"signal {mux.name} must be the multiplexer of {msg.name}, an unsigned integer "
                f"that holds page {top}",
            )
            return
        mapped = {mux.name}
        for v, lane, name in pages:
            page = page_of(v, lane)
            for pf in E2E_PAGE_FIELDS:
                sname = page_signal(name, lane, pf)
                sig = find_signal(msg, sname)
                where = f"page {page} ({name} lane {lane + 1})"
                if sig is None:
                    self.report.error(
                        f"{cfg.key}.message",
                        f"signal {sname!r} of {where} is not in {msg.name}; quadvote dbc "
                        "writes the frame",
                    )
                    continue
                mapped.add(sname)
                width = 3 if pf.name == "state" else 1
                if (
                    list(sig.multiplexer_ids or ()) != [page]
                    or not is_integer_signal(sig)
                    or sig.is_signed
                    or sig.length < width
                ):
                    self.report.error(
                        f"{cfg.key}.message",
                        f"signal {sname} must be an unsigned integer of {where} only "
                        f"({mux.name} = {page})",
                    )
        self.unmapped(f"{cfg.key}.message", msg, mapped)

    # -- ids and files ---------------------------------------------------------------
    def id_checks(self) -> None:
        """No output id is also an input; no used id or name is defined twice in one file."""
        for slot, (name, where) in self.outputs.items():
            if slot in self.inputs:
                self.report.error(
                    where,
                    f"{name} is sent by quadvote but is also an input ({self.inputs[slot][1]})",
                )
        used = set(self.inputs) | set(self.outputs)
        by_key: dict[int, list[str]] = {}
        for m in self.db.messages:
            by_key.setdefault(frame_key(m.frame_id, m.is_extended_frame), []).append(m.name)
        for slot, names in by_key.items():
            if len(names) > 1 and slot in used:
                self.report.error(
                    "dbc", f"{self.files}: messages {', '.join(names)} share one frame id"
                )
        used_names = {name for name, _ in (*self.inputs.values(), *self.outputs.values())}
        for name in sorted(used_names):
            if self.names.count(name) > 1:
                self.report.error("dbc", f"{self.files}: message {name} is defined twice")

    def lenient_warning(self) -> None:
        if self.config.dbc_strict:
            return
        if not self.objections:
            self.report.warn(
                "dbc_strict",
                f"false, but {self.files} load strictly as well: leave dbc_strict out",
            )
            return
        listed = "; ".join(f"{name}: {why}" for name, why in self.objections.items())
        self.report.warn(
            "dbc_strict",
            f"false: loaded as cantools' non-strict mode does; strict mode objects to "
            f"{len(self.objections)} message(s): {listed}",
        )

    # -- the whole config --------------------------------------------------------------
    def run(self) -> Report:
        for var in self.config.variables:
            self.sensor_checks(var)
            self.output_checks(var)
        self.reset_conditions()
        self.status_checks()
        self.e2e_status_checks()
        self.id_checks()
        self.lenient_warning()
        return self.report


def uses_e2e(config: GatewayConfig) -> bool:
    """Whether any input of ``config`` is E2E-protected (then Resets must be too)."""
    return any(s.e2e is not None for v in config.variables for s in v.sensors)


def check(config: GatewayConfig, db: Database) -> Report:
    """Every problem of ``config`` against ``db`` (errors and warnings)."""
    return _Checker(config, db).run()


def require_valid(config: GatewayConfig, db: Database) -> Report:
    """Raise :class:`DbcError` for the first error; return the report (its warnings)."""
    report = check(config, db)
    report.raise_first()
    return report


def load_checked(config: GatewayConfig) -> tuple[Database, Report]:
    """Load the config's DBC files and check the config against them."""
    db = load_config_dbc(config)
    return db, require_valid(config, db)


# --------------------------------------------------------------------------- --verbose


def _where(msg: Message, sig: Signal) -> str:
    cond = mux_condition(msg, sig)
    return f"{sig.name} in {msg.name} ({format_id(msg)})" + (f" when {cond}" if cond else "")


def describe_lanes(config: GatewayConfig, db: Database) -> list[str]:
    """One line per lane: where its value and its validity come from, and which form of
    validity the config resolved to (for ``check-config --verbose``; the config is valid)."""
    lines = []
    for var in config.variables:
        readers: dict[tuple[str, str], list[int]] = {}
        for i, s in enumerate(var.sensors):
            if s.validity is not None:
                readers.setdefault((s.validity.message, s.validity.signal), []).append(i + 1)
        for i, s in enumerate(var.sensors):
            msg = db.get_message_by_name(s.message)
            head = f"{var.name} lane {i + 1}: value {_where(msg, msg.get_signal_by_name(s.value))}"
            ref = s.validity
            if ref is None:
                lines.append(
                    f"{head}; no validity signal (form: none): valid whenever the value is "
                    f"fresh (newer than {s.timeout_s:g} s)"
                )
                continue
            qmsg = db.get_message_by_name(ref.message)
            qsig = qmsg.get_signal_by_name(ref.signal)
            notes = [f"form: {s.form}"]
            if qmsg is msg:
                where = f"{qsig.name} of the same message"
                cond = mux_condition(qmsg, qsig)
                if cond:
                    where += f" when {cond}"
                if cond != mux_condition(msg, msg.get_signal_by_name(s.value)):
                    notes.append(
                        f"other frames than the value: 0 when older than {s.timeout_s:g} s"
                    )
            else:
                where = _where(qmsg, qsig)
                notes.append(f"its own message: 0 when older than {s.timeout_s:g} s")
            others = [n for n in readers[ref.message, ref.signal] if n != i + 1]
            if others:
                notes.append(f"shared with lane{'s' * (len(others) > 1)} {_and(others)}")
            valid = " or ".join(str(v) for v in s.valid_values)
            lines.append(f"{head}; validity {where} ({', '.join(notes)}), valid when {valid}")
    return lines


def _and(items: Sequence[object]) -> str:
    words = [str(x) for x in items]
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"
