"""The ``bus`` section: one bus, or a list of named redundant buses, and what goes where.

A single mapping is the one bus the gateway opens (named ``bus``). A list names two
or more buses (ARINC 825 / CANaerospace style redundancy: every sensor transmits
on each), each with its own interface, channel, FD flag and options. Then:

* a sensor is accepted from every bus, or from the buses its ``buses`` names
  (sensors that share a message must name the same buses: a frame is accepted
  or refused as a whole);
* an output and a status message are sent on every bus, or on those their
  ``buses`` names; the E2E status frame and the bus status frame go where the
  heartbeat goes;
* a log channel (BLF and ASC channel numbers from 1, candump interface names)
  maps to a bus by its ``log_channel`` (default: the bus's position from 1, and
  its channel name), for replay, sweep and play;
* ``bus_status`` names the bus status frame (one page per bus: frames, errors,
  disconnects, bus-off, silent time), by default ``<status prefix>_BusStatus``,
  sent when the DBC has it.

This module reads the YAML; which bus a frame came from and what it does with the
samples is :mod:`gateway.core.redundancy`'s business.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from gateway.errors import ConfigError
from gateway.files.schema import Section, shown_value

if TYPE_CHECKING:
    from gateway.files.config.status import StatusConfig
    from gateway.files.config.variables import VariableConfig

#: can.Bus arguments that have their own keys and may not hide in bus.options
_BUS_OWN_KEYS = ("interface", "channel", "fd", "bitrate", "resume_s")
#: a bus name: short, and usable in a DBC signal name (the bus status frame's pages)
BUS_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,15}$")
#: the name of the one bus of a config that lists none
SINGLE_BUS = "bus"
#: how many buses the bus status frame's page number tells apart
MAX_BUSES = 8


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
    #: the bus's name (events, the bus status frame, ``buses:`` of sensors and outputs)
    name: str = SINGLE_BUS
    #: the channels of a recorded log that carried this bus (as the log numbers them)
    log_channels: tuple[str, ...] = ()


def parse_buses(top: Section) -> tuple[BusConfig, ...]:
    """``bus``: a mapping (the one bus) or a list of two or more named buses."""
    value = top.raw("bus", {})
    if not isinstance(value, list):
        return (_bus(Section(value, "bus", top.source), 0, named=False),)
    if len(value) < 2 or len(value) > MAX_BUSES:
        raise top.fail(
            "bus", f"must list 2 to {MAX_BUSES} buses (or be one mapping for one bus)", value
        )
    buses = [_bus(Section(item, f"bus[{i}]", top.source), i, named=True)
             for i, item in enumerate(value)]  # fmt: skip
    seen: dict[Any, str] = {}
    for i, b in enumerate(buses):
        where = f"{top.source}: bus[{i}]"
        for what, key in (
            ("name", ("name", b.name.lower())),
            ("channel", ("channel", b.interface, str(b.channel))),
            *((f"log_channel {c!r}", ("log", c)) for c in b.log_channels),
        ):
            if key in seen:
                raise ConfigError(f"{where}: {what} is also {seen[key]}'s (got {b.name!r})")
            seen[key] = f"bus[{i}]"
    return tuple(buses)


def _bus(s: Section, index: int, *, named: bool) -> BusConfig:
    name = SINGLE_BUS
    if named or s.has("name"):
        name = s.string("name")
        if not BUS_NAME_RE.match(name):
            raise s.fail("name", "must be a short name of letters, digits and _ (A, B, left)", name)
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
            raise options.fail(
                key, f"set it as {s.path}.{key}, not in {s.path}.options", options.raw(key)
            )
    opts = {str(k): options.raw(str(k)) for k in options.data}
    options.done()
    logs = _log_channels(s, index, channel) if named else ()
    s.done()
    return BusConfig(interface, channel, fd, bitrate, MappingProxyType(opts), resume_s, name, logs)


def _log_channels(s: Section, index: int, channel: str | int) -> tuple[str, ...]:
    """``log_channel``: one channel of a log, or a list; default the bus's position from 1
    (BLF, ASC) and its channel (candump's interface name)."""
    value = s.raw("log_channel", None)
    if value is None:
        return tuple(dict.fromkeys((str(index + 1), str(channel))))
    items = value if isinstance(value, list) else [value]
    if not items or any(isinstance(c, bool) or not isinstance(c, (str, int)) for c in items):
        raise s.fail("log_channel", "must be a log channel (1, can0) or a list of them", value)
    out = tuple(str(c) for c in items)
    if len(set(out)) != len(out):
        raise s.fail("log_channel", "lists a channel twice", value)
    return out


def log_channel_map(buses: Sequence[BusConfig]) -> dict[str, str] | None:
    """Log channel -> bus name for redundant buses (a log's frames to their buses); None
    for one bus (every frame of the log is its)."""
    if len(buses) < 2:
        return None
    return {c: b.name for b in buses for c in b.log_channels}


def read_bus_names(s: Section, key: str = "buses") -> tuple[str, ...] | None:
    """A sensor's, output's or status message's ``buses``: a bus name or a list of them;
    left out (or null): every bus. Whether the names exist is :func:`check_bus_names`'s."""
    value = s.raw(key, None)
    if value is None:
        return None
    items = [value] if isinstance(value, str) else value
    if (
        not isinstance(items, list)
        or not items
        or not all(isinstance(n, str) and BUS_NAME_RE.match(n) for n in items)
    ):
        raise s.fail(key, "must be a bus name or a list of bus names", value)
    if len(set(items)) != len(items):
        raise s.fail(key, "names a bus twice", value)
    return tuple(items)


def check_bus_names(
    source: str,
    buses: Sequence[BusConfig],
    variables: Sequence[VariableConfig],
    statuses: Sequence[StatusConfig],
) -> None:
    """Every ``buses`` names buses of the ``bus`` list, and sensors that share a message
    name the same ones (a frame is accepted or refused whole)."""
    names = [b.name for b in buses]

    def known(key: str, named: tuple[str, ...] | None) -> None:
        for n in named or ():
            if n not in names:
                raise ConfigError(
                    f"{source}: {key}.buses: no bus named {n!r} (buses: {', '.join(names)})"
                )

    by_message: dict[str, tuple[tuple[str, ...] | None, str]] = {}
    for var in variables:
        for sensor in var.sensors:
            known(sensor.key, sensor.buses)
            want = None if sensor.buses is None else tuple(sorted(sensor.buses))
            for message in {sensor.message, *(() if sensor.validity is None else
                                               (sensor.validity.message,))}:  # fmt: skip
                other = by_message.setdefault(message, (want, sensor.key))
                if other[0] != want:
                    raise ConfigError(
                        f"{source}: {sensor.key}.buses: {_shown(sensor.buses)}, but {other[1]} "
                        f"reads {message} too and names {_shown(other[0])}: sensors that share "
                        "a message must name the same buses"
                    )
        known(var.output.key, var.output.buses)
    for st in statuses:
        known(st.key, st.buses)


def _shown(named: tuple[str, ...] | None) -> str:
    return "every bus" if named is None else shown_value(list(named))
