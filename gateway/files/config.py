"""The gateway configuration: YAML -> one frozen, validated :class:`GatewayConfig`.

Everything is read through :class:`gateway.files.schema.Section`, so every bad key is
a one-line :class:`ConfigError` naming the file and the key path
(``variables[1].sensors[2].value``; list indices count from 0, as in YAML
path tools). Unknown keys are errors. Relative paths (``dbc``, ``record``, a
``params`` file) are relative to the config file, so a config directory can be
moved as a whole.

This module checks what the YAML alone can tell; whether the named messages
and signals exist and fit is :mod:`gateway.canbus.dbc`'s job (``quadvote check-config``
runs both).

``dbc`` names one DBC file or a list of them (messages are looked up across
all); ``dbc_strict: false`` loads them as cantools' non-strict mode does. A
sensor's ``validity`` is a signal of the value's message, a ``{message, signal}``
mapping (a message of its own, with its own freshness), or ``null`` (the lane is
valid whenever its value is fresh); docs/config.md has the worked examples.

Output signal names default to the bench DBC's convention, ``<prefix>_Voted``,
``<prefix>_Valid1`` ... with ``prefix`` the variable's name, so a DBC that follows
it needs only ``output: {message: ...}``. A name given explicitly must exist in
the DBC; a defaulted optional one (faded, fault bits, counter ...) is simply not
sent when the message has no such signal. ``null`` switches an optional one off.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from gateway.core.reset import Condition, LocalResetPolicy, ResetPolicy
from gateway.errors import ConfigError
from gateway.files.paramfile import load_params, params_from_mapping
from gateway.files.schema import Section, shown_value
from gateway.files.yamlfile import read_yaml
from gateway.voter.params import Params
from gateway.voter.roles import ROLES

#: frames are voted on a timer, or as soon as every fresh sample of the cycle is in
MODES = ("timer", "frame")


@dataclass(frozen=True)
class StatusRole:
    """One signal of the status frame: its config key, default name ``<prefix>_<suffix>``,
    the width ``quadvote dbc`` gives it, whether it wraps modulo its range (the others
    saturate at their maximum), what it counts (the DBC comment) and its value table.
    ``generated``: ``quadvote dbc`` makes it unless switched off (the others only when the
    config names them: the defaults fill one classic frame)."""

    name: str
    suffix: str
    bits: int
    wraps: bool
    text: str
    choices: tuple[tuple[int, str], ...] = ()
    generated: bool = True


#: the status frame's roles, in the order ``quadvote dbc`` lays them out
STATUS_ROLES: tuple[StatusRole, ...] = (
    StatusRole("cycles", "Cycle", 16, True, "Voting cycles since start (wraps)."),
    StatusRole("overruns", "Overruns", 8, False, "Cycles whose work overran the next deadline."),
    StatusRole(
        "late_cycles", "LateCycles", 8, False, "Cycles started later than the lateness limit."
    ),
    StatusRole("bus_errors", "BusErrors", 8, False, "CAN error frames received."),
    StatusRole(
        "frames_rejected",
        "FramesRejected",
        8,
        False,
        "Input frames rejected: wrong length, undecodable, remote.",
    ),
    StatusRole("tx_errors", "TxErrors", 8, False, "Output frames not sent (queue full, timeout)."),
    StatusRole(
        "bus_off",
        "BusOff",
        1,
        False,
        "Controller is bus-off, or reported bus-off since the previous status frame.",
        ((0, "BusOn"), (1, "BusOff")),
    ),
    StatusRole(
        "mode", "Mode", 1, False, "Voting trigger mode.", ((0, "Timer"), (1, "FrameTriggered"))
    ),
    StatusRole("min_quality", "MinQuality", 3, False, "Lowest quality over all voted variables."),
    StatusRole(
        "e2e_failures",
        "E2EFailures",
        8,
        False,
        "Input frames that failed their E2E check (CRC, counter).",
        generated=False,
    ),
    StatusRole(
        "missed_deadlines",
        "SkippedDeadlines",
        8,
        False,
        "Cycle slots skipped because the work of an earlier one overran.",
        generated=False,
    ),
    StatusRole(
        "record_dropped",
        "RecordDropped",
        8,
        False,
        "Maintenance record entries lost to a full queue.",
        generated=False,
    ),
    StatusRole(
        "disconnects",
        "Disconnects",
        8,
        False,
        "Outages of the bus interface (one per outage, however long).",
        generated=False,
    ),
    StatusRole(
        "frames_shed",
        "FramesShed",
        16,
        False,
        "Input frames dropped undecoded: more arrived than a cycle could decode.",
        generated=False,
    ),
    StatusRole(
        "backlog_cycles",
        "BacklogCycles",
        8,
        False,
        "Cycles that voted on time with input frames still queued.",
        generated=False,
    ),
    StatusRole(
        "bus_off_count",
        "BusOffCount",
        8,
        False,
        "Bus-off reports of the CAN controller.",
        generated=False,
    ),
)
#: a config may put the status roles in one message or two (the heartbeat, the health frame)
MAX_STATUS_MESSAGES = 2
#: status roles whose value wraps modulo the signal's range (the others saturate)
WRAPPING_STATUS = frozenset(r.name for r in STATUS_ROLES if r.wraps)

#: can.Bus arguments that have their own keys and may not hide in bus.options
_BUS_OWN_KEYS = ("interface", "channel", "fd", "bitrate", "resume_s")
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class BusConfig:
    """The python-can bus, always opened with an explicit interface and channel
    (:func:`gateway.canbus.bus.bus_kwargs` turns it into ``can.Bus`` arguments)."""

    interface: str = "socketcan"
    channel: str | int = "vcan0"
    fd: bool = False
    bitrate: int | None = None
    options: Mapping[str, Any] = dataclasses.field(default_factory=lambda: MappingProxyType({}))
    #: after an outage, voting resumes within this many seconds of the link coming back
    resume_s: float = 0.5


@dataclass(frozen=True)
class RealtimeConfig:
    """Optional SCHED_FIFO priority, mlockall and CPU affinity (applied by gateway.daemon.rt)."""

    priority: int | None = None
    lock_memory: bool = False
    cpus: tuple[int, ...] | None = None
    cpu_dma_latency_us: int | None = None  # PM QoS request held while running
    freeze_gc: bool = True  # gc.freeze() after start-up and reloads (gateway.daemon.loop)


@dataclass(frozen=True)
class SignalRef:
    """A signal of a message in the DBC, with the config key that named it (for errors).

    ``frame_id``: the id ``quadvote dbc`` gives the message when it generates it
    (a Reset source), and the id check-config expects; None: any.
    """

    message: str
    signal: str
    key: str
    frame_id: int | None = None
    e2e: E2EConfig | None = None  # a Reset source's protection


@dataclass(frozen=True)
class ValidityRef:
    """Where a lane's input validity comes from.

    ``mapping``: named as ``{message, signal}`` (the validity has its own message,
    decoded and aged on its own) rather than as a signal of the value's message.
    ``shared``: the config says that this signal serves several lanes on purpose.
    """

    message: str
    signal: str
    mapping: bool
    shared: bool
    key: str


@dataclass(frozen=True)
class E2EConfig:
    """End-to-end protection of one message (gateway.canbus.e2e; docs/e2e.md).

    ``profile``: 1 or 2 (AUTOSAR E2E, CRC and alive counter), or 0 for the alive
    counter alone (``profile: alive``). ``data_id`` None: the message's frame id.
    ``crc``/``counter``: the DBC signals of the header (``crc`` None for profile 0).
    """

    profile: int
    max_delta_counter: int
    data_id_mode: str
    data_id: int | None
    data_id_list: bytes
    crc: str | None
    counter: str
    key: str


@dataclass(frozen=True)
class SensorConfig:
    """One of the four lanes of a variable: its value signal and where its validity is.

    ``validity`` None: the lane has no validity signal and is valid whenever its
    value is fresh (a timed-out lane is still invalid, so the flagged-fault window
    sees it).
    """

    message: str
    value: str
    validity: ValidityRef | None
    timeout_s: float
    valid_values: tuple[int, ...]
    key: str
    e2e: E2EConfig | None = None  # the variable's e2e, with this sensor's signals

    @property
    def form(self) -> str:
        """The validity form the config used: signal (a name in the value's message),
        mapping ({message, signal}) or none."""
        if self.validity is None:
            return "none"
        return "mapping" if self.validity.mapping else "signal"


@dataclass(frozen=True)
class OutputSignal:
    """One output role (``valid`` of lane 2, ``voted`` ...) mapped to a DBC signal name.

    ``explicit`` tells whether the config named it (then it must exist in the DBC)
    or it is the default name (then, for an optional role, it may be absent).
    """

    role: str
    lane: int | None  # 0..3 for per-signal roles, None for per-variable ones
    name: str
    required: bool
    explicit: bool
    key: str


@dataclass(frozen=True)
class OutputConfig:
    message: str
    signals: tuple[OutputSignal, ...]
    key: str
    frame_id: int | None = None  # the id to generate it with and to expect; None: any
    e2e: E2EConfig | None = None  # protection of the output frames


@dataclass(frozen=True)
class StatusConfig:
    message: str
    signals: tuple[OutputSignal, ...]  # role in STATUS_ROLES, lane None
    key: str  # "status", or "status[i]" when the config lists them
    frame_id: int | None = None
    prefix: str = "QV"
    #: the roles ``quadvote dbc`` gives a signal of this message when it generates it
    generated: frozenset[str] = frozenset(r.name for r in STATUS_ROLES if r.generated)


@dataclass(frozen=True)
class E2EStatusConfig:
    """The E2E status frame (docs/e2e.md): a multiplexed message, one page per protected
    sensor with the newest verdict and the counts per reason.

    ``explicit``: the config names it (then the DBC must have it); otherwise it is the
    default for a config with protected inputs, sent when the DBC has it.
    """

    message: str
    prefix: str  # the page number signal is <prefix>_E2EPage
    key: str
    frame_id: int | None = None
    explicit: bool = True


@dataclass(frozen=True)
class VariableConfig:
    name: str
    sensors: tuple[SensorConfig, ...]  # exactly 4, lanes 1..4
    output: OutputConfig
    params: Params
    params_source: str  # the file, or "<config>: variables[i].params" when inline
    reset: tuple[SignalRef, ...]
    key: str


@dataclass(frozen=True)
class GatewayConfig:
    source: str  # the config file (or "<embedded demo>") for messages
    dbc_files: tuple[Path, ...]  # every DBC, in the config's order
    dbc_strict: bool  # cantools' strict loading (overlapping signals refuse a file)
    bus: BusConfig
    rate_hz: float
    mode: str
    realtime: RealtimeConfig
    record: Path | None
    status: StatusConfig | None  # the status (heartbeat) message
    status_every: int  # the status frames every N cycles, 0: never
    late_threshold_s: float | None  # a late cycle wakes later than this; None: period / 10
    reset: tuple[SignalRef, ...]
    variables: tuple[VariableConfig, ...]
    # gateway.core.reset: edges, rate limit, inhibit conditions, the local source
    reset_policy: ResetPolicy = dataclasses.field(default_factory=ResetPolicy)
    e2e_status: E2EStatusConfig | None = None  # the E2E status frame (pages per sensor)
    #: the second status message (the health frame: the counters the heartbeat has no
    #: room for), sent with the status frame
    health: StatusConfig | None = None

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def status_messages(self) -> tuple[StatusConfig, ...]:
        """The status messages, in the config's order: the heartbeat, then the health frame."""
        return tuple(st for st in (self.status, self.health) if st is not None)

    def variable(self, name: str) -> VariableConfig:
        for var in self.variables:
            if var.name == name:
                return var
        names = ", ".join(v.name for v in self.variables)
        raise ConfigError(f"{self.source}: no variable {name!r} (variables: {names})")

    def with_bus(
        self, interface: str | None = None, channel: str | int | None = None
    ) -> GatewayConfig:
        """This config with the bus interface and/or channel replaced (CLI overrides)."""
        bus = self.bus
        if interface is not None:
            bus = dataclasses.replace(bus, interface=interface)
        if channel is not None:
            bus = dataclasses.replace(bus, channel=channel)
        return dataclasses.replace(self, bus=bus)


# ---------------------------------------------------------------------------- reading


def load_config(path: str | Path) -> GatewayConfig:
    """Read and validate a gateway config file (not yet checked against its DBC)."""
    p = Path(path)
    return parse_config(read_yaml(p), str(p), p.resolve().parent)


def default_config() -> GatewayConfig:
    """The embedded demo config (python-can's virtual bus, the embedded DBC)."""
    path = Path(__file__).resolve().parent.parent / "data" / "demo.yaml"
    return parse_config(read_yaml(path), "<embedded demo.yaml>", path.parent)


def parse_config(data: Any, source: str, base: Path) -> GatewayConfig:
    """Validate parsed YAML; ``base`` is the directory relative paths start from."""
    top = Section(data, source=source)
    dbc = _dbc_files(top, base)
    dbc_strict = top.boolean("dbc_strict", True)
    bus = _bus(top)
    rate = top.number("rate_hz", gt=0, le=10000)
    mode = top.string("mode", "timer", choices=MODES)
    realtime = _realtime(top)
    record = _optional_path(top, "record", base)
    statuses = _status(top)
    status = statuses[0] if statuses else None
    status_every = top.integer("status_every", 1, ge=0, le=1_000_000)
    late = None
    if top.raw("late_threshold_s", None) is not None:
        late = top.number("late_threshold_s", gt=0, lt=1.0 / rate)
    reset = _reset_sources(top, "reset", ())
    top.raw("reset", None)

    raw_vars = top.listing("variables")
    if not raw_vars:
        raise top.fail("variables", "must list at least one variable", raw_vars)
    variables: list[VariableConfig] = []
    seen: dict[str, str] = {}
    for i, item in enumerate(raw_vars):
        var = _variable(Section(item, f"variables[{i}]", source), source, base, rate, reset)
        if var.name in seen:
            raise ConfigError(
                f"{source}: {var.key}.name: duplicate variable name "
                f"(also {seen[var.name]}) (got {var.name!r})"
            )
        seen[var.name] = var.key
        variables.append(var)
    _check_reset_sources(source, variables)
    reset_policy = _reset_policy(top, rate, base, [v.name for v in variables])
    e2e_status = _e2e_status(top, status, variables)
    top.done()
    return GatewayConfig(
        source=source,
        dbc_files=dbc,
        dbc_strict=dbc_strict,
        bus=bus,
        rate_hz=rate,
        mode=mode,
        realtime=realtime,
        record=record,
        status=status,
        status_every=status_every,
        late_threshold_s=late,
        reset=reset,
        variables=tuple(variables),
        reset_policy=reset_policy,
        e2e_status=e2e_status,
        health=statuses[1] if len(statuses) > 1 else None,
    )


def _check_reset_sources(source: str, variables: list[VariableConfig]) -> None:
    """A Reset may not come from a message that carries a sensor value or validity.

    Such a "source" is set on every sensor frame: the voter would be reset every
    cycle and could never declare a fault.
    """
    sensors: dict[str, str] = {}
    for var in variables:
        for sensor in var.sensors:
            sensors.setdefault(sensor.message, sensor.key)
            if sensor.validity is not None:
                sensors.setdefault(sensor.validity.message, sensor.validity.key)
    for var in variables:
        for ref in var.reset:
            if ref.message in sensors:
                raise ConfigError(
                    f"{source}: {ref.key}.message: a Reset cannot come from {ref.message}, "
                    f"which carries sensor values and validities ({sensors[ref.message]}); "
                    "give the Reset a message of its own"
                )


def _reset_policy(top: Section, rate: float, base: Path, names: list[str]) -> ResetPolicy:
    s = top.section("reset_policy", {})
    interval = s.number("min_interval_s", 1.0, ge=0)
    conditions = []
    for j, item in enumerate(s.listing("allow_when", [])):
        c = Section(item, f"{s.key_path('allow_when')}[{j}]", s.source)
        message, signal = _name(c, "message"), _name(c, "signal")
        values = c.listing("values", [1])
        if not values or any(isinstance(v, bool) or not isinstance(v, int) for v in values):
            raise c.fail("values", "must be a list of whole numbers", values)
        timeout = c.number("timeout_s", 3.0 / rate, gt=0)
        _check_timeout(c, "timeout_s", timeout, rate)
        c.done()
        conditions.append(Condition(message, signal, frozenset(values), timeout, c.path))
    local = _local_reset(s, base, names)
    s.done()
    return ResetPolicy(interval, tuple(conditions), local)


def _local_reset(s: Section, base: Path, names: list[str]) -> LocalResetPolicy:
    """``reset_policy.local``: true/false, or ``{enabled, socket, variables}``."""
    key = s.key_path("local")
    value = s.raw("local", None)
    if value is None:
        return LocalResetPolicy(key=key)
    if isinstance(value, bool):
        return LocalResetPolicy(enabled=value, key=key)
    if not isinstance(value, Mapping):
        raise s.fail("local", "must be true, false or {enabled, socket, variables}", value)
    m = Section(value, key, s.source)
    enabled = m.boolean("enabled", True)
    socket = _optional_path(m, "socket", base)
    variables: tuple[str, ...] | None = None
    if m.raw("variables", None) is not None:
        items = m.listing("variables")
        if not items or not all(isinstance(n, str) for n in items):
            raise m.fail("variables", "must list variable names (or be null: all)", items)
        for n in items:
            if n not in names:
                raise m.fail("variables", f"no variable {n!r} (variables: {', '.join(names)})")
        if len(set(items)) != len(items):
            raise m.fail("variables", "lists a variable twice", items)
        variables = tuple(items)
    m.done()
    return LocalResetPolicy(enabled, socket, variables, key)


def _optional_path(s: Section, key: str, base: Path) -> Path | None:
    return None if s.raw(key, None) is None else _path(s, key, base)


def _path(s: Section, key: str, base: Path) -> Path:
    return _resolve(s.string(key), base)


def _resolve(value: str, base: Path) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def _dbc_files(top: Section, base: Path) -> tuple[Path, ...]:
    """``dbc``: one file name, or a list of them (the outputs can live in a file of their own)."""
    value = top.raw("dbc")
    if not isinstance(value, list):
        if not isinstance(value, str) or not value:
            raise top.fail("dbc", "must be a DBC file name, or a list of them", value)
        return (_resolve(value, base),)
    if not value:
        raise top.fail("dbc", "must list at least one DBC file", value)
    out: list[Path] = []
    for j, item in enumerate(value):
        where = f"{top.source}: dbc[{j}]"
        if not isinstance(item, str) or not item:
            raise ConfigError(f"{where}: must be a DBC file name (got {shown_value(item)})")
        p = _resolve(item, base)
        if p in out:
            raise ConfigError(f"{where}: names the same file as dbc[{out.index(p)}] ({item!r})")
        out.append(p)
    return tuple(out)


def _frame_id(s: Section) -> int | None:
    """``frame_id``: the message's id (above 0x7FF: an extended id), None when not given."""
    if s.raw("frame_id", None) is None:
        return None
    return s.integer("frame_id", ge=0, le=0x1FFFFFFF)


def _name(s: Section, key: str, default: Any = None) -> str:
    """A DBC-style name (message, signal, variable): no spaces, no odd characters."""
    value = s.string(key) if default is None else s.string(key, default)
    if not _NAME_RE.match(value):
        raise s.fail(key, "must be a name of letters, digits and _ (as in a DBC)", value)
    return value


def _bus(top: Section) -> BusConfig:
    s = top.section("bus", {})
    interface = s.string("interface", "socketcan")
    channel = s.raw("channel", "vcan0")
    if isinstance(channel, bool) or not isinstance(channel, (str, int)) or channel == "":
        raise s.fail("channel", "must be a channel name or number", channel)
    fd = s.boolean("fd", False)
    bitrate = None if s.raw("bitrate", None) is None else s.integer("bitrate", ge=1)
    resume_s = s.number("resume_s", 0.5, gt=0, le=60)
    options = s.section("options", {})
    for key in _BUS_OWN_KEYS:
        if options.has(key):
            raise options.fail(key, f"set it as bus.{key}, not in bus.options", options.raw(key))
    opts = {str(k): options.raw(str(k)) for k in options.data}
    options.done()
    s.done()
    return BusConfig(interface, channel, fd, bitrate, MappingProxyType(opts), resume_s)


def _realtime(top: Section) -> RealtimeConfig:
    s = top.section("realtime", {})
    priority = None if s.raw("priority", None) is None else s.integer("priority", ge=1, le=99)
    lock = s.boolean("lock_memory", False)
    cpus: tuple[int, ...] | None = None
    if s.raw("cpus", None) is not None:
        items = s.listing("cpus")
        if not items:
            raise s.fail("cpus", "must list at least one CPU number (or be left out)", items)
        for c in items:
            if isinstance(c, bool) or not isinstance(c, int) or c < 0:
                raise s.fail("cpus", "must be a list of CPU numbers (0, 1, ...)", items)
        if len(set(items)) != len(items):
            raise s.fail("cpus", "lists a CPU twice", items)
        cpus = tuple(items)
    latency = None
    if s.raw("cpu_dma_latency_us", None) is not None:
        latency = s.integer("cpu_dma_latency_us", ge=0, le=2_000_000_000)
    freeze_gc = s.boolean("freeze_gc", True)
    s.done()
    return RealtimeConfig(priority, lock, cpus, latency, freeze_gc)


def _reset_ref(s: Section) -> SignalRef:
    message, signal = _name(s, "message"), _name(s, "signal")
    e2e = None
    if s.raw("e2e", None) is not None:
        e2e = _e2e(s.section("e2e"), message.removesuffix("_Data"), signal_keys=True)
    ref = SignalRef(message, signal, s.path, _frame_id(s), e2e)
    s.done()
    return ref


_E2E_PROFILES = {1: 1, 2: 2, "alive": 0}


def _e2e(
    s: Section,
    prefix: str,
    signal_keys: bool,
    crc: str | None = None,
    counter: str | None = None,
    data_id: int | None = None,
) -> E2EConfig:
    """An ``e2e`` mapping; ``signal_keys``: it may name ``crc``, ``counter`` and ``data_id``
    itself (a Reset source, an output), else those come from the sensor."""
    raw = s.raw("profile")
    if isinstance(raw, bool) or raw not in _E2E_PROFILES:
        raise s.fail("profile", "must be 1, 2 or alive", raw)
    profile = _E2E_PROFILES[raw]
    modulus = 15 if profile == 1 else 16
    delta = s.integer("max_delta_counter", 1, ge=1, le=modulus - 1)
    mode = s.string("data_id_mode", "both", choices=("both", "alt", "low", "nibble"))
    id_list = b""
    if profile == 2:
        items = s.listing("data_id_list")
        if len(items) != 16 or any(
            isinstance(b, bool) or not isinstance(b, int) or not 0 <= b <= 255 for b in items
        ):
            raise s.fail("data_id_list", "must list 16 bytes (0..255)", items)
        id_list = bytes(items)
    elif s.has("data_id_list"):
        raise s.fail("data_id_list", "is for profile 2", s.raw("data_id_list"))
    if signal_keys:
        if s.raw("data_id", None) is not None:
            data_id = s.integer("data_id", ge=0, le=0xFFFF)
        crc = _name(s, "crc", f"{prefix}_CRC") if profile else None
        counter = _name(s, "counter", f"{prefix}_Counter")
    if profile == 0 and s.has("data_id_mode"):
        raise s.fail("data_id_mode", "is for profiles 1 and 2 (alive has no CRC)")
    s.done()
    assert counter is not None
    return E2EConfig(profile, delta, mode, data_id, id_list, crc, counter, s.path)


def _reset_sources(s: Section, key: str, default: tuple[SignalRef, ...]) -> tuple[SignalRef, ...]:
    """``reset``: a {message, signal} mapping, a list of them, or null for none."""
    if not s.has(key):
        return default
    value = s.raw(key)
    if value is None:
        return ()
    if isinstance(value, list):
        if not value:
            raise s.fail(key, "must list at least one {message, signal} (or be null)", value)
        return tuple(
            _reset_ref(Section(v, f"{s.key_path(key)}[{j}]", s.source)) for j, v in enumerate(value)
        )
    return (_reset_ref(s.section(key)),)


def _status(top: Section) -> tuple[StatusConfig, ...]:
    """``status``: one status message (a name or ``{message, prefix, frame_id, signals}``),
    or a list of one or two such: the heartbeat, then the health frame.

    Every role of :data:`STATUS_ROLES` is on at most one signal. A role a message's
    ``signals`` names is on that message; a role no message names is on its home: the
    heartbeat for the heartbeat roles (``generated``), the second message for the rest
    (the first when there is only one); ``null`` switches it off there.
    """
    value = top.raw("status", None)
    if value is None:
        return ()
    if isinstance(value, list):
        if not 1 <= len(value) <= MAX_STATUS_MESSAGES:
            raise top.fail(
                "status", "must list one or two status messages (the heartbeat, then health)",
                value,
            )  # fmt: skip
        items = [(v, f"status[{i}]") for i, v in enumerate(value)]
    else:
        items = [(value, "status")]
    # (section, message, prefix, frame_id, signals section, explicit names)
    parsed: list[tuple[Section, str, str, int | None, Section, dict[str, str | None]]] = []
    named: dict[str, str] = {}  # role -> the key that put it on a signal
    for raw, key in items:
        s = Section({"message": raw} if isinstance(raw, str) else raw, key, top.source)
        message = _name(s, "message")
        prefix = _name(s, "prefix", "QV")
        names = s.section("signals", {})
        explicit: dict[str, str | None] = {}
        for role in STATUS_ROLES:
            if not names.has(role.name):
                continue
            name = None if names.raw(role.name) is None else _name(names, role.name)
            explicit[role.name] = name
            if name is not None:
                where = names.key_path(role.name)
                if role.name in named:
                    raise names.fail(
                        role.name,
                        f"{role.name} is already on a signal ({named[role.name]}): "
                        "a status role goes on one signal",
                        name,
                    )
                named[role.name] = where
        names.done()
        frame_id = _frame_id(s)
        s.done()
        for earlier in parsed:
            if earlier[1] == message:
                raise s.fail("message", f"is also {earlier[0].path}.message", message)
        parsed.append((s, message, prefix, frame_id, names, explicit))
    out = []
    for i, (s, message, prefix, frame_id, names, explicit) in enumerate(parsed):
        signals, generated = [], set()
        for role in STATUS_ROLES:
            home = 0 if role.generated or len(parsed) == 1 else 1
            if role.name in explicit:
                name = explicit[role.name]
                if name is None:
                    continue
                generated.add(role.name)
                signals.append(
                    OutputSignal(role.name, None, name, False, True, names.key_path(role.name))
                )
            elif i == home and role.name not in named:
                if role.generated or i > 0:
                    generated.add(role.name)
                name = f"{prefix}_{role.suffix}"
                signals.append(
                    OutputSignal(role.name, None, name, False, False, names.key_path(role.name))
                )
        out.append(
            StatusConfig(message, tuple(signals), s.path, frame_id, prefix, frozenset(generated))
        )
    return tuple(out)


def _e2e_status(
    top: Section, status: StatusConfig | None, variables: list[VariableConfig]
) -> E2EStatusConfig | None:
    """``e2e_status``: a message name or ``{message, prefix, frame_id}``; null: none. Left
    out, a config with protected inputs has ``<status prefix>_E2EStatus``, sent when the
    DBC has it (``quadvote dbc`` makes it)."""
    from gateway.canbus.e2e import E2E_MAX_VARIABLES

    protected = any(s.e2e is not None for v in variables for s in v.sensors)
    if not top.has("e2e_status"):
        if not protected:
            return None
        prefix = status.prefix if status is not None else "QV"
        return E2EStatusConfig(f"{prefix}_E2EStatus", prefix, "e2e_status", None, False)
    value = top.raw("e2e_status")
    if value is None:
        return None
    if isinstance(value, str):
        value = {"message": value}
    s = Section(value, "e2e_status", top.source)
    message = _name(s, "message")
    prefix = _name(s, "prefix", "QV")
    frame_id = _frame_id(s)
    s.done()
    if not protected:
        raise top.fail("e2e_status", "needs E2E-protected inputs (e2e: on a variable)", value)
    protected_vars = [v for v in variables if any(x.e2e is not None for x in v.sensors)]
    if variables.index(protected_vars[-1]) >= E2E_MAX_VARIABLES:
        raise top.fail(
            "e2e_status",
            f"pages tell apart the first {E2E_MAX_VARIABLES} variables only: put the protected "
            "ones first",
        )
    return E2EStatusConfig(message, prefix, "e2e_status", frame_id, True)


def _output(s: Section, var_name: str) -> OutputConfig:
    """The output message and a signal name for every role of :data:`ROLES` it carries."""
    message = _name(s, "message", f"{var_name}_Vote")
    prefix = _name(s, "prefix", var_name)
    signals: list[OutputSignal] = []
    for role in ROLES:
        key, explicit = role.name, s.has(role.name)
        if explicit and s.raw(key) is None:
            if role.required:
                raise s.fail(key, "is required and cannot be null")
            continue
        if not role.lanes:
            name = _name(s, key) if explicit else f"{prefix}_{role.suffix}"
            signals.append(OutputSignal(key, None, name, role.required, explicit, s.key_path(key)))
            continue
        if explicit:
            names = s.listing(key)
            if len(names) != 4 or not all(isinstance(n, str) and _NAME_RE.match(n) for n in names):
                raise s.fail(key, "must list 4 signal names, one per lane", names)
        else:
            names = [f"{prefix}_{role.suffix}{i}" for i in (1, 2, 3, 4)]
        for lane, name in enumerate(names):
            path = f"{s.key_path(key)}[{lane}]"
            signals.append(OutputSignal(key, lane, name, role.required, explicit, path))
    frame_id = _frame_id(s)
    e2e = None
    if s.raw("e2e", None) is not None:
        section = s.section("e2e")
        e2e = _e2e(section, prefix, signal_keys=True)
        if e2e.profile == 0:
            raise section.fail("profile", "must be 1 or 2 for an output (alive has no CRC)")
    s.done()
    return OutputConfig(message, tuple(signals), s.path, frame_id, e2e)


def _validity(s: Section, message: str) -> ValidityRef | None:
    """``validity``: a signal of the value's message, a ``{message, signal, shared}``
    mapping, or null (left out: the same) for a lane without a validity signal."""
    value = s.raw("validity", None)
    key = s.key_path("validity")
    if value is None:
        return None
    if isinstance(value, str):
        return ValidityRef(message, _name(s, "validity"), False, False, key)
    if not isinstance(value, Mapping):
        raise s.fail(
            "validity",
            "must be a signal of the value's message, a {message, signal} mapping, or null",
            value,
        )
    m = Section(value, key, s.source)
    ref = ValidityRef(
        _name(m, "message", message), _name(m, "signal"), True, m.boolean("shared", False), key
    )
    m.done()
    return ref


def _sensor(s: Section, default_timeout: float, rate: float, e2e: Section | None) -> SensorConfig:
    message = _name(s, "message")
    value = _name(s, "value")
    validity = _validity(s, message)
    protection = None
    if e2e is not None:
        prefix = value.removesuffix("_Value")
        crc = _name(s, "crc", f"{prefix}_CRC")
        counter = _name(s, "counter", f"{prefix}_Counter")
        data_id = None if s.raw("data_id", None) is None else s.integer("data_id", ge=0, le=0xFFFF)
        copy = Section(e2e.data, e2e.path, e2e.source)
        protection = _e2e(copy, prefix, False, crc, counter, data_id)
        if protection.profile == 0:
            if s.has("crc"):
                raise s.fail("crc", "has no use with e2e profile alive (no CRC)", s.raw("crc"))
            protection = dataclasses.replace(protection, crc=None)
    else:
        for key in ("crc", "counter", "data_id"):
            if s.has(key):
                raise s.fail(key, "needs e2e: on the variable", s.raw(key))
    timeout = s.number("timeout_s", default_timeout, gt=0)
    if validity is None and s.has("valid_values"):
        raise s.fail(
            "valid_values",
            "needs a validity signal (validity is null: the lane is valid whenever its value "
            "is fresh)",
        )
    raw_valid = s.raw("valid_values", [1])
    if (
        not isinstance(raw_valid, list)
        or not raw_valid
        or any(isinstance(v, bool) or not isinstance(v, int) for v in raw_valid)
    ):
        raise s.fail("valid_values", "must be a list of whole numbers", raw_valid)
    s.done()
    _check_timeout(s, "timeout_s", timeout, rate)
    return SensorConfig(message, value, validity, timeout, tuple(raw_valid), s.path, protection)


def _check_timeout(s: Section, key: str, timeout: float, rate: float) -> None:
    period = 1.0 / rate
    if timeout < period * (1 - 1e-9):
        raise s.fail(key, f"must be at least one cycle ({period:g} s at rate_hz {rate:g})", timeout)


def _params(s: Section, source: str, base: Path, rate: float) -> tuple[Params, str]:
    value = s.raw("params")
    if isinstance(value, str):
        p = Path(value).expanduser()
        p = p if p.is_absolute() else base / p
        params = load_params(p)
        where = str(p)
    elif isinstance(value, Mapping):
        where = f"{source}: {s.key_path('params')}"
        params = params_from_mapping(value, source=where)
    else:
        raise s.fail("params", "must be a parameter file name or a mapping of parameters", value)
    if params.rate_hz != rate:
        raise s.fail(
            "params",
            f"rate_hz {params.rate_hz:g} of the voter parameters ({where}) "
            f"must equal the config's rate_hz {rate:g}",
        )
    return params, where


def _variable(
    s: Section, source: str, base: Path, rate: float, reset: tuple[SignalRef, ...]
) -> VariableConfig:
    name = _name(s, "name")
    timeout = s.number("timeout_s", 3.0 / rate, gt=0)
    _check_timeout(s, "timeout_s", timeout, rate)
    raw_sensors = s.listing("sensors")
    if len(raw_sensors) != 4:
        raise s.fail("sensors", f"must list exactly 4 sensors (got {len(raw_sensors)})")
    e2e = s.section("e2e") if s.raw("e2e", None) is not None else None
    sensors = tuple(
        _sensor(Section(item, f"{s.key_path('sensors')}[{j}]", source), timeout, rate, e2e)
        for j, item in enumerate(raw_sensors)
    )
    output = _output(s.section("output", {}), name)
    params, where = _params(s, source, base, rate)
    var_reset = _reset_sources(s, "reset", reset)
    s.raw("reset", None)
    s.done()
    return VariableConfig(name, sensors, output, params, where, var_reset, s.path)
