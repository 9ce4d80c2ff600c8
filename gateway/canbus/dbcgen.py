"""DBC definitions of quadvote's own frames: the output, status and Reset messages of a config.

``quadvote dbc`` writes them into a DBC of their own for a config whose DBC files
do not define them yet, and ``dbc/generate.py`` makes the bench DBC's frames with
the same functions, so the two can never drift apart.

* **Ids**: the config's ``frame_id`` where it gives one, else the lowest ids from
  ``first_id`` up that no input DBC uses (standard 11-bit ids).
* **Output message**: one signal per role the variable's output carries (the
  role table), laid out in the table's order from bit 0, Intel byte order: the
  physical values (voted, faded), the quality (3 bits), each per-lane role's four
  bits starting on a multiple of 4, the per-variable bits, and the rolling counter
  in the last nibble. A role is generated when it is required, when the config
  names it, or when the table marks it ``generated`` and the config does not
  switch it off with ``null``.
* **Value scaling**: the voted and faded signals hold the variable's range at the
  resolution of its inputs. The range is the voter's range limits and 0: a sample
  outside the limits is never taken as a lane's value (its last value in range is
  held), so neither the vote nor the faded value can leave them, and both are 0
  before the first valid sample. The scale is the finest scale of the four value
  signals (a vote adds no resolution to its inputs); for IEEE float inputs, the
  largest power of ten at most a hundredth of the voter's finest threshold. The
  width is what that needs, rounded up to whole bytes while the message still
  fits its frame (8 bytes, or the bus's CAN FD length).
* **Status and Reset**: the status signals of :data:`gateway.files.config.STATUS_ROLES`
  packed in order (those it marks ``generated``, and those the config names); a
  second status message (the health frame) gets every role the heartbeat leaves; a
  Reset message gets one bit per Reset signal the config names, after an AUTOSAR
  E2E header (CRC byte 0, alive counter in the low nibble of byte 1) when a Reset
  source protects it.
* **E2E status**: for a config with protected inputs, the multiplexed E2E status
  frame of :data:`gateway.canbus.e2e.E2E_PAGE_FIELDS`: one page per protected sensor.
* **Bus status**: for a config with redundant buses, the multiplexed bus status
  frame of :data:`gateway.canbus.bus_page.BUS_PAGE_FIELDS`: one page per bus.

The definitions are :class:`~gateway.canbus.dbctext.MessageDef` objects;
:mod:`gateway.canbus.dbctext` writes them as DBC text.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from cantools.database.can import Database, Signal

from gateway.canbus.bus_page import BUS_PAGE_BITS, BUS_PAGE_FIELDS, bus_mux, bus_signal
from gateway.canbus.dbc import FD_LENGTHS, find_message, find_signal, frame_key
from gateway.canbus.dbctext import NO_NODE, MessageDef, SignalDef, num
from gateway.canbus.e2e import E2E_PAGE_BITS, E2E_PAGE_FIELDS, page_of, page_signal
from gateway.errors import DbcError
from gateway.files.config import (
    STATUS_ROLES,
    E2EConfig,
    GatewayConfig,
    OutputSignal,
    SignalRef,
    StatusConfig,
    VariableConfig,
)
from gateway.voter.roles import (
    BY_NAME,
    FAULT_EVENTS,
    QUALITY,
    RESTART_EVENTS,
    VALIDITY_EVENTS,
    VALUE,
    describe,
)

#: the paper, as the generated DBC comments cite it
PAPER = "Oliveira & Galvao, 'A four-signal voting algorithm for aircraft redundant sensors'"
QUALITY_CHOICES = (
    (0, "NoValidSignal"),
    (1, "OneSignal"),
    (2, "TwoSignals"),
    (3, "ThreeSignals"),
    (4, "FourSignals"),
)


@dataclass(frozen=True)
class ValueFormat:
    """How the voted and faded values of a variable are carried."""

    scale: float
    bits: int
    signed: bool
    minimum: float
    maximum: float
    unit: str

    def describe(self) -> str:
        return (
            f"{self.bits} bits {'signed' if self.signed else 'unsigned'} at {num(self.scale)} "
            f"{self.unit} for {num(self.minimum)}..{num(self.maximum)}".replace("  ", " ")
        )


@dataclass(frozen=True)
class Nodes:
    """The node names of the generated frames (DBC ``BU_``)."""

    gateway: str = "QUADVOTE"
    consumers: tuple[str, ...] = ()  # receivers of the outputs and the status frame
    reset_sender: str = NO_NODE


# --------------------------------------------------------------------------- formats


def _bits_for(lo_raw: int, hi_raw: int) -> tuple[int, bool]:
    """The fewest bits (and signedness) that hold every raw value in lo_raw..hi_raw."""
    if lo_raw < 0:
        n = 1
        while -(1 << (n - 1)) > lo_raw or (1 << (n - 1)) - 1 < hi_raw:
            n += 1
        return n, True
    return max(1, hi_raw.bit_length()), False


def value_format(
    lower: float, upper: float, inputs: Sequence[Signal], thresholds: Iterable[float], unit: str
) -> ValueFormat:
    """The voted/faded format of a variable (see the module docstring)."""
    lo, hi = min(lower, 0.0), max(upper, 0.0)
    scales = [abs(float(sig.conversion.scale)) for sig in inputs if not sig.is_float]
    if len(scales) < len(inputs):  # a float input: a hundredth of the finest threshold
        finest = min(t for t in thresholds if t > 0) / 100.0
        scales.append(10.0 ** math.floor(math.log10(finest)))
    scale = min(scales)
    lo_raw, hi_raw = math.floor(lo / scale + 1e-9), math.ceil(hi / scale - 1e-9)
    bits, signed = _bits_for(lo_raw, hi_raw)
    return ValueFormat(scale, bits, signed, lo_raw * scale, hi_raw * scale, unit)


def _thresholds(var: VariableConfig) -> list[float]:
    p = var.params
    return [
        p.miscompare.instant_threshold,
        p.miscompare.persistent_on,
        p.miscompare.persistent_off,
        p.split.small_threshold,
        p.split.large_threshold,
        p.oscillation.amplitude_threshold,
    ]


# --------------------------------------------------------------------------- layout


def _widen(fmt: ValueFormat, bits: int) -> ValueFormat:
    """The format with ``bits`` bits (the range a wider signal could carry is not claimed)."""
    return ValueFormat(fmt.scale, bits, fmt.signed, fmt.minimum, fmt.maximum, fmt.unit)


def _layout(
    specs: Sequence[OutputSignal], fmt: ValueFormat, counter_bits: int = 4
) -> tuple[list[tuple[OutputSignal, int, int]], int]:
    """(spec, start, length) of each output signal in the role table's order, and the end bit."""
    placed: list[tuple[OutputSignal, int, int]] = []
    at = 0
    groups: dict[str, list[OutputSignal]] = {}
    for spec in specs:
        groups.setdefault(spec.role, []).append(spec)
    for role_name, members in groups.items():
        role = BY_NAME[role_name]
        if role.kind == VALUE:
            width = fmt.bits
        elif role.kind == QUALITY:
            width = 3
        elif role.name == "counter":
            at = -(-at // counter_bits) * counter_bits
            width = counter_bits
        else:
            width = 1
        if role.lanes:
            at = -(-at // 4) * 4  # each lane group starts on a nibble
        for spec in sorted(members, key=lambda s: -1 if s.lane is None else s.lane):
            placed.append((spec, at, width))
            at += width
    return placed, at


def _frame_bytes(bits: int, fd: bool) -> int | None:
    """The payload length for ``bits`` bits, None when no frame of the bus holds them."""
    need = -(-bits // 8)
    if need <= 8:
        return need
    if not fd:
        return None
    return min((n for n in FD_LENGTHS if n >= need), default=None)


def _signal(
    name: str,
    start: int,
    length: int,
    receivers: tuple[str, ...],
    comment: str,
    top: int = 1,
    choices: tuple[tuple[int, str], ...] = (),
    fmt: ValueFormat | None = None,
) -> SignalDef:
    """An unsigned integer signal 0..``top``, or a physical value in ``fmt``."""
    if fmt is not None:
        return SignalDef(
            name, start, length, fmt.signed, fmt.scale, 0.0, fmt.minimum, fmt.maximum,
            fmt.unit, receivers, comment,
        )  # fmt: skip
    return SignalDef(name, start, length, False, 1.0, 0.0, 0, top, "", receivers, comment, choices)


def _generated(specs: Iterable[OutputSignal]) -> list[OutputSignal]:
    """The output signals ``quadvote dbc`` makes: required, named, or generated by default."""
    out = []
    for spec in specs:
        role = BY_NAME[spec.role]
        if role.required or spec.explicit or role.generated:
            out.append(spec)
    return out


def _choices(role_name: str) -> tuple[tuple[int, str], ...]:
    role = BY_NAME[role_name]
    if role.kind == QUALITY:
        return QUALITY_CHOICES
    if role.events == VALIDITY_EVENTS:
        return ((0, "Invalid"), (1, "Valid"))
    if role.events == FAULT_EVENTS:
        return ((0, "Ok"), (1, "Fault"))
    if role.events == RESTART_EVENTS:
        return ((0, "No"), (1, "Restarted"))
    return ()


def output_message(
    var: VariableConfig,
    frame_id: int,
    fmt: ValueFormat,
    *,
    fd: bool,
    cycle_ms: int | None,
    nodes: Nodes,
    title: str | None = None,
    where: str = "",
) -> MessageDef:
    """The output message of ``var`` with its values in ``fmt`` (widened to whole bytes when
    the frame still holds it)."""
    specs = _generated(var.output.signals)
    wide = _widen(fmt, -(-fmt.bits // 8) * 8)
    placed, end = _layout(specs, wide)
    length = _frame_bytes(end, fd)
    if length is None or wide.bits > 64:
        placed, end = _layout(specs, fmt)
        length = _frame_bytes(end, fd)
        wide = fmt
    if length is None:
        raise DbcError(
            f"{where}{var.output.key}: the output of {var.name} needs {end} bits (voted and "
            f"faded {fmt.describe()}): more than {'64 bytes' if fd else 'a classic CAN frame'}; "
            f"{'' if fd else 'set bus.fd: true, or '}switch roles off (faded: null, ...)"
        )
    receivers = nodes.consumers or (NO_NODE,)
    signals = []
    for spec, start, width in placed:
        role = BY_NAME[spec.role]
        if role.kind == VALUE:
            sd = _signal(spec.name, start, width, receivers, describe(role), fmt=wide)
        else:
            top = 4 if role.kind == QUALITY else (1 << width) - 1
            text = describe(role, spec.lane)
            sd = _signal(spec.name, start, width, receivers, text, top, _choices(spec.role))
        signals.append(sd)
    what = title or var.name
    return MessageDef(
        var.output.message,
        frame_id,
        length,
        nodes.gateway,
        tuple(signals),
        f"Voted {what} with quality, consolidated validities and fault reasons of its four "
        f"lanes ({PAPER}).",
        cycle_ms,
        f"voted and faded {wide.describe()}",
    )


#: the comments of the two status messages (the generated DBC's CM_ BO_)
STATUS_TEXT = "Gateway heartbeat. Counters saturate at their maximum; the cycle counter wraps."
HEALTH_TEXT = (
    "Gateway health: the counters the heartbeat has no room for (overload, outages, record "
    "drops, E2E), sent right after each heartbeat. Counters since start, saturating at their "
    "maximum."
)


def status_message(
    config: GatewayConfig,
    frame_id: int,
    *,
    nodes: Nodes,
    cycle_ms: int | None,
    status: StatusConfig | None = None,
) -> MessageDef:
    """A status message (default: the heartbeat, ``config.status``): the signals of the
    roles it generates (:attr:`StatusConfig.generated`), packed in table order."""
    st = status if status is not None else config.status
    assert st is not None
    names = {s.role: s.name for s in st.signals if s.role in st.generated}
    receivers = nodes.consumers or (NO_NODE,)
    signals = []
    at = 0
    for role in STATUS_ROLES:
        if role.name not in names:
            continue
        top = (1 << role.bits) - 1 if role.name != "min_quality" else 4
        signals.append(
            _signal(names[role.name], at, role.bits, receivers, role.text, top, role.choices)
        )
        at += role.bits
    length = _frame_bytes(at, config.bus.fd)
    if length is None:
        raise DbcError(
            f"{config.source}: {st.key}: the status signals need {at} bits, more than one frame "
            f"holds: switch some off ({st.key}.signals.<role>: null) or list a second status "
            "message"
        )
    if not signals:
        raise DbcError(f"{config.source}: {st.key}: no status signal left to generate")
    return MessageDef(
        st.message,
        frame_id,
        length,
        nodes.gateway,
        tuple(signals),
        STATUS_TEXT if st is config.status else HEALTH_TEXT,
        cycle_ms,
    )


def reset_message(
    name: str,
    frame_id: int,
    refs: Mapping[str, Sequence[str]],
    *,
    nodes: Nodes,
    titles: Mapping[str, str],
    n_variables: int,
    e2e: E2EConfig | None = None,
) -> MessageDef:
    """A Reset command message: one bit per signal; ``refs`` maps each signal to the
    variables it resets. With ``e2e``, the AUTOSAR header first: the CRC in byte 0, the
    alive counter in the low nibble of byte 1, the bits from byte 2."""
    signals = []
    first = 0
    if e2e is not None:
        assert e2e.crc is not None  # an E2E Reset source has a CRC (profile 1 or 2)
        signals += [
            _signal(e2e.crc, 0, 8, (nodes.gateway,), E2E_CRC_TEXT.format(e2e.profile), 255),
            _signal(e2e.counter, 8, 4, (nodes.gateway,), E2E_COUNTER_TEXT, 15),
        ]
        first = 16
    for at, (signal, variables) in enumerate(refs.items(), first):
        if len(variables) == n_variables and n_variables > 1:
            text = "1 = reset every voted variable."
        elif len(variables) == 1:
            text = f"1 = reset the {titles.get(variables[0], variables[0])} voter."
        else:
            text = f"1 = reset the voters of {', '.join(variables)}."
        idle = ((0, "Idle"), (1, "Reset"))
        signals.append(_signal(signal, at, 1, (nodes.gateway,), text, 1, idle))
    return MessageDef(
        name,
        frame_id,
        max(1, -(-(first + len(refs)) // 8)),
        nodes.reset_sender,
        tuple(signals),
        "Reset command: clears every fault indication, persistence counter and miscompare "
        f"filter of the voter for one cycle per frame ({PAPER}, section 2.3).",
        None,
    )


#: the comments of a generated E2E header (docs/e2e.md)
E2E_CRC_TEXT = "AUTOSAR E2E profile {} CRC over the Data ID and the frame (docs/e2e.md)."
E2E_COUNTER_TEXT = "AUTOSAR E2E alive counter, +1 per frame."


def _paged_message(
    message: str,
    frame_id: int,
    nodes: Nodes,
    cycle_ms: int | None,
    mux: tuple[str, int, str, tuple[tuple[int, str], ...]],
    pages: list[tuple[int, list[tuple[str, int, int, str, tuple[tuple[int, str], ...]]]]],
    comment: str,
) -> MessageDef:
    """A multiplexed 8-byte status frame: ``mux`` (name, bits, comment, page names) and per
    page its signals (name, start, bits, comment, choices), unsigned integers."""
    receivers = nodes.consumers or (NO_NODE,)
    name, bits, text, names = mux
    head = _signal(name, 0, bits, receivers, text, (1 << bits) - 1, names)
    signals = [dataclasses.replace(head, mux="M")]
    for page, fields in pages:
        for sname, start, width, ftext, choices in fields:
            sd = _signal(sname, start, width, receivers, ftext, (1 << width) - 1, choices)
            signals.append(dataclasses.replace(sd, mux=f"m{page}"))
    return MessageDef(message, frame_id, 8, nodes.gateway, tuple(signals), comment, cycle_ms)


def e2e_status_message(
    config: GatewayConfig, frame_id: int, *, nodes: Nodes, cycle_ms: int | None
) -> MessageDef:
    """The E2E status frame: one page per protected sensor (gateway.canbus.e2e's page layout)."""
    cfg = config.e2e_status
    assert cfg is not None
    pages = [
        (page_of(v, lane), var.name, lane)
        for v, var in enumerate(config.variables)
        for lane, sensor in enumerate(var.sensors)
        if sensor.e2e is not None
    ]
    names = tuple((page, f"{name}_{lane + 1}") for page, name, lane in pages)
    mux = (
        f"{cfg.prefix}_E2EPage",
        E2E_PAGE_BITS,
        "The sensor this page is about: 4 x variable + lane - 1 (config order).",
        names,
    )
    fields = [
        (
            page,
            [
                (
                    page_signal(name, lane, f),
                    f.start,
                    f.bits,
                    f"{f.text[:-1]}: {name} lane {lane + 1}.",
                    f.choices,
                )
                for f in E2E_PAGE_FIELDS
            ],
        )
        for page, name, lane in pages
    ]
    return _paged_message(
        cfg.message, frame_id, nodes, cycle_ms, mux, fields,
        "E2E status of the protected sensors: one page per sensor, the next page with every "
        "status frame; the newest frame's verdict and the frames refused per reason since "
        "start (saturating at 8191).",
    )  # fmt: skip


def bus_status_message(
    config: GatewayConfig, frame_id: int, *, nodes: Nodes, cycle_ms: int | None
) -> MessageDef:
    """The bus status frame: one page per bus (gateway.canbus.bus_page's page layout)."""
    cfg = config.bus_status
    assert cfg is not None
    names = config.bus_names
    mux = (
        bus_mux(cfg.prefix),
        BUS_PAGE_BITS,
        "The bus this page is about: its position in the config's bus list, from 0.",
        tuple(enumerate(names)),
    )
    fields = [
        (
            page,
            [
                (
                    bus_signal(cfg.prefix, name, f),
                    f.start,
                    f.bits,
                    f"{f.text[:-1]}: bus {name}.",
                    f.choices,
                )
                for f in BUS_PAGE_FIELDS
            ],
        )
        for page, name in enumerate(names)
    ]
    return _paged_message(
        cfg.message, frame_id, nodes, cycle_ms, mux, fields,
        "Health of each redundant bus: one page per bus, the next page with every status "
        "frame; counters since start, saturating (the frame counter wraps).",
    )  # fmt: skip


# --------------------------------------------------------------------------- planning


@dataclass
class _Ids:
    """Hands out frame ids: the ones asked for (reserved first), else the lowest free ones
    from ``next`` up."""

    used: set[int]
    next: int
    given: dict[int, str] = field(default_factory=dict)

    def reserve(self, want: int | None, name: str, key: str) -> None:
        if want is None:
            return
        slot = frame_key(want, want > 0x7FF)
        if slot in self.used:
            owner = self.given.get(slot, "the id of a message of an input DBC")
            raise DbcError(f"{key}: frame_id 0x{want:X} of {name} is already {owner}")
        self.used.add(slot)
        self.given[slot] = name

    def take(self, want: int | None, name: str, key: str) -> int:
        if want is not None:
            return want  # reserved
        while self.next in self.used:
            self.next += 1
        if self.next > 0x7FF:
            raise DbcError(f"{key}: no standard frame id left for {name}: give it a frame_id")
        fid = self.next
        self.used.add(fid)
        self.given[fid] = name
        return fid


def _reset_plan(
    config: GatewayConfig, db: Database
) -> tuple[dict[str, tuple[dict[str, list[str]], int | None, str]], dict[str, E2EConfig]]:
    """Missing Reset messages: name -> (signal -> variables, frame_id, config key), and the
    protection of those a source protects."""
    plan: dict[str, tuple[dict[str, list[str]], int | None, str]] = {}
    protected: dict[str, E2EConfig] = {}

    def add(ref: SignalRef, variables: list[str]) -> None:
        if find_message(db, ref.message) is not None:
            return
        if ref.e2e is not None:
            protected.setdefault(ref.message, ref.e2e)
        signals, fid, key = plan.setdefault(ref.message, ({}, None, ref.key))
        if ref.frame_id is not None:
            if fid is not None and fid != ref.frame_id:
                raise DbcError(
                    f"{config.source}: {ref.key}.frame_id: 0x{ref.frame_id:X}, but {key} gives "
                    f"{ref.message} 0x{fid:X}"
                )
            plan[ref.message] = (signals, ref.frame_id, ref.key)
        for v in variables:
            members = signals.setdefault(ref.signal, [])
            if v not in members:
                members.append(v)

    for ref in config.reset:
        add(ref, [])
    for var in config.variables:
        for ref in var.reset:
            add(ref, [var.name])
    return plan, protected


def plan(
    config: GatewayConfig,
    db: Database,
    *,
    first_id: int = 0x300,
    nodes: Nodes | None = None,
    titles: Mapping[str, str] | None = None,
) -> list[MessageDef]:
    """The output, Reset and status messages ``config`` needs and ``db`` does not define
    (ids handed out in that order: the outputs get the lowest, the highest priority).

    ``db`` holds the input DBCs: every sensor message must be in it (the value
    signals set each variable's output format), and its ids are never reused.
    """
    nodes = nodes or Nodes()
    titles = titles or {}
    src = f"{config.source}: "
    missing = [
        f"{s.key}.message ({s.message})"
        for v in config.variables
        for s in v.sensors
        if find_message(db, s.message) is None
    ]
    if missing:
        raise DbcError(
            f"{src}{missing[0]}: sensor messages must be in the input DBC files "
            f"(quadvote dbc makes only quadvote's own frames)"
            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
        )
    ids = _Ids({frame_key(m.frame_id, m.is_extended_frame) for m in db.messages}, first_id)
    period_ms = 1000.0 / config.rate_hz
    cycle = round(period_ms) if abs(period_ms - round(period_ms)) < 1e-9 else None
    resets, protected = _reset_plan(config, db)
    outputs = [v for v in config.variables if find_message(db, v.output.message) is None]
    statuses = [st for st in config.status_messages if find_message(db, st.message) is None]
    es = config.e2e_status
    e2e_status = es if es is not None and find_message(db, es.message) is None else None
    bs = config.bus_status
    bus_status = bs if bs is not None and find_message(db, bs.message) is None else None
    for var in outputs:
        ids.reserve(var.output.frame_id, var.output.message, f"{src}{var.output.key}.frame_id")
    for name, (_signals, fid, key) in resets.items():
        ids.reserve(fid, name, f"{src}{key}.frame_id")
    for st in statuses:
        ids.reserve(st.frame_id, st.message, f"{src}{st.key}.frame_id")
    if e2e_status is not None:
        ids.reserve(e2e_status.frame_id, e2e_status.message, f"{src}e2e_status.frame_id")
    if bus_status is not None:
        ids.reserve(bus_status.frame_id, bus_status.message, f"{src}bus_status.frame_id")
    out: list[MessageDef] = []
    for var in outputs:
        inputs = []
        for s in var.sensors:
            sig = find_signal(db.get_message_by_name(s.message), s.value)
            if sig is None:
                raise DbcError(f"{src}{s.key}.value: signal {s.value!r} is not in {s.message}")
            inputs.append(sig)
        fmt = value_format(
            var.params.range.lower, var.params.range.upper, inputs, _thresholds(var),
            inputs[0].unit or "",
        )  # fmt: skip
        fid = ids.take(var.output.frame_id, var.output.message, f"{src}{var.output.key}")
        out.append(
            output_message(
                var,
                fid,
                fmt,
                fd=config.bus.fd,
                cycle_ms=cycle,
                nodes=nodes,
                title=titles.get(var.name),
                where=src,
            )
        )
    for name, (signals, fid, key) in resets.items():
        for signal in signals:
            if not signals[signal]:  # the top-level source: every variable
                signals[signal] = [v.name for v in config.variables]
        out.append(
            reset_message(
                name,
                ids.take(fid, name, src + key),
                signals,
                nodes=nodes,
                titles=titles,
                n_variables=len(config.variables),
                e2e=protected.get(name),
            )
        )
    every = config.status_every * period_ms
    status_cycle = round(every) if every and abs(every - round(every)) < 1e-9 else None
    for st in statuses:
        fid = ids.take(st.frame_id, st.message, f"{src}{st.key}")
        out.append(status_message(config, fid, nodes=nodes, cycle_ms=status_cycle, status=st))
    if e2e_status is not None:
        fid = ids.take(e2e_status.frame_id, e2e_status.message, f"{src}e2e_status")
        out.append(e2e_status_message(config, fid, nodes=nodes, cycle_ms=status_cycle))
    if bus_status is not None:
        fid = ids.take(bus_status.frame_id, bus_status.message, f"{src}bus_status")
        out.append(bus_status_message(config, fid, nodes=nodes, cycle_ms=status_cycle))
    return out
