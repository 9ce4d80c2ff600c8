"""The config's top level and the :class:`GatewayConfig` that holds every section.

Reads ``dbc``, ``rate_hz``, ``mode``, ``realtime``, ``reload``, ``record`` and the status
cadence itself (``bus`` through :mod:`gateway.files.config.buses`), hands each other
section to its own module, and runs the checks across sections (a Reset source against
the sensor messages, the E2E status frame against the protected variables, the buses
named) once they are all read.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gateway.core.reset import ResetPolicy
from gateway.errors import ConfigError
from gateway.files.config.buses import BusConfig, check_bus_names, parse_buses
from gateway.files.config.reset import (
    SignalRef,
    check_reset_sources,
    parse_reset_policy,
    parse_reset_sources,
)
from gateway.files.config.status import (
    BusStatusConfig,
    E2EStatusConfig,
    StatusConfig,
    parse_bus_status,
    parse_e2e_status,
    parse_status,
)
from gateway.files.config.values import optional_path, resolve
from gateway.files.config.variables import VariableConfig, parse_variable
from gateway.files.schema import Section, shown_value
from gateway.files.yamlfile import read_yaml

#: frames are voted on a timer, or as soon as every fresh sample of the cycle is in
MODES = ("timer", "frame")


@dataclass(frozen=True)
class RealtimeConfig:
    """Optional SCHED_FIFO priority, mlockall and CPU affinity (applied by gateway.daemon.rt)."""

    priority: int | None = None
    lock_memory: bool = False
    cpus: tuple[int, ...] | None = None
    cpu_dma_latency_us: int | None = None  # PM QoS request held while running
    freeze_gc: bool = True  # gc.freeze() after start-up and reloads (gateway.daemon.loop)


@dataclass(frozen=True)
class ReloadConfig:
    """How a SIGHUP reload is bounded (gateway.daemon.reload): the time its child process
    has to read, check and build the config, and the memory it may take beyond what it
    starts with. The running config's bounds apply to the next reload."""

    timeout_s: float = 10.0
    memory_mb: int = 512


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
    #: every bus, in the config's order (one: ``(bus,)``); ``bus`` is the first
    buses: tuple[BusConfig, ...] = ()
    bus_status: BusStatusConfig | None = None  # the bus status frame (a page per bus)

    def __post_init__(self) -> None:
        if not self.buses:
            object.__setattr__(self, "buses", (self.bus,))

    @property
    def bus_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.buses)

    reload: ReloadConfig = dataclasses.field(default_factory=ReloadConfig)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file this config was read from: itself, its DBC and parameter files (the
        inputs no output may overwrite)."""
        params = [Path(v.params_source) for v in self.variables]  # inline: no such file
        return (Path(self.source), *self.dbc_files, *params)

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
        """This config with the bus interface and/or channel replaced (CLI overrides).

        With several buses, ``interface`` applies to each and ``channel`` is refused:
        one channel cannot name two buses (:meth:`with_channels` can)."""
        if channel is not None and len(self.buses) > 1:
            raise ConfigError(
                f"{self.source}: a channel override names one bus, but bus lists "
                f"{len(self.buses)} ({', '.join(self.bus_names)}): set their channels in the config"
            )
        buses = self.buses
        if interface is not None:
            buses = tuple(dataclasses.replace(b, interface=interface) for b in buses)
        if channel is not None:
            buses = (dataclasses.replace(buses[0], channel=channel),)
        return dataclasses.replace(self, bus=buses[0], buses=buses)

    def with_channels(self, channels: dict[str, str | int], interface: str | None = None
                      ) -> GatewayConfig:  # fmt: skip
        """This config with each named bus on another channel (tests, the bench)."""
        buses = tuple(
            dataclasses.replace(
                b, channel=channels.get(b.name, b.channel), interface=interface or b.interface
            )
            for b in self.buses
        )
        return dataclasses.replace(self, bus=buses[0], buses=buses)


# ---------------------------------------------------------------------------- reading


def load_config(path: str | Path) -> GatewayConfig:
    """Read and validate a gateway config file (not yet checked against its DBC)."""
    p = Path(path)
    return parse_config(read_yaml(p), str(p), p.resolve().parent)


def default_config() -> GatewayConfig:
    """The embedded demo config (python-can's virtual bus, the embedded DBC)."""
    path = Path(__file__).parents[2] / "data" / "demo.yaml"
    return parse_config(read_yaml(path), "<embedded demo.yaml>", path.parent)


def parse_config(data: Any, source: str, base: Path) -> GatewayConfig:
    """Validate parsed YAML; ``base`` is the directory relative paths start from."""
    top = Section(data, source=source)
    dbc = _dbc_files(top, base)
    dbc_strict = top.boolean("dbc_strict", True)
    buses = parse_buses(top)
    rate = top.number("rate_hz", gt=0, le=10000)
    mode = top.string("mode", "timer", choices=MODES)
    realtime = _realtime(top)
    reload = _reload(top)
    record = optional_path(top, "record", base)
    statuses = parse_status(top)
    status = statuses[0] if statuses else None
    status_every = top.integer("status_every", 1, ge=0, le=1_000_000)
    late = None
    if top.raw("late_threshold_s", None) is not None:
        late = top.number("late_threshold_s", gt=0, lt=1.0 / rate)
    reset = parse_reset_sources(top, "reset", ())
    top.raw("reset", None)

    raw_vars = top.listing("variables")
    if not raw_vars:
        raise top.fail("variables", "must list at least one variable", raw_vars)
    variables: list[VariableConfig] = []
    seen: dict[str, str] = {}
    for i, item in enumerate(raw_vars):
        var = parse_variable(Section(item, f"variables[{i}]", source), source, base, rate, reset)
        if var.name in seen:
            raise ConfigError(
                f"{source}: {var.key}.name: duplicate variable name "
                f"(also {seen[var.name]}) (got {var.name!r})"
            )
        seen[var.name] = var.key
        variables.append(var)
    check_reset_sources(source, variables)
    reset_policy = parse_reset_policy(top, rate, base, [v.name for v in variables])
    e2e_status = parse_e2e_status(top, status, variables)
    check_bus_names(source, buses, variables, statuses)
    bus_status = parse_bus_status(top, status, len(buses))
    top.done()
    return GatewayConfig(
        source=source,
        dbc_files=dbc,
        dbc_strict=dbc_strict,
        bus=buses[0],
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
        buses=buses,
        bus_status=bus_status,
        reload=reload,
    )


def _dbc_files(top: Section, base: Path) -> tuple[Path, ...]:
    """``dbc``: one file name, or a list of them (the outputs can live in a file of their own)."""
    value = top.raw("dbc")
    if not isinstance(value, list):
        if not isinstance(value, str) or not value:
            raise top.fail("dbc", "must be a DBC file name, or a list of them", value)
        return (resolve(value, base),)
    if not value:
        raise top.fail("dbc", "must list at least one DBC file", value)
    out: list[Path] = []
    for j, item in enumerate(value):
        where = f"{top.source}: dbc[{j}]"
        if not isinstance(item, str) or not item:
            raise ConfigError(f"{where}: must be a DBC file name (got {shown_value(item)})")
        p = resolve(item, base)
        if p in out:
            raise ConfigError(f"{where}: names the same file as dbc[{out.index(p)}] ({item!r})")
        out.append(p)
    return tuple(out)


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


def _reload(top: Section) -> ReloadConfig:
    s = top.section("reload", {})
    timeout_s = s.number("timeout_s", ReloadConfig.timeout_s, gt=0, le=3600)
    memory_mb = s.integer("memory_mb", ReloadConfig.memory_mb, ge=16, le=1_048_576)
    s.done()
    return ReloadConfig(timeout_s, memory_mb)
