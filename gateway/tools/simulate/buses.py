"""A scenario on redundant buses: each sensor frame on every bus it goes on, cuts, babble.

With a config of two or more buses, every sensor frame of a cycle is sent on each
bus its sensors are accepted from (the config's ``buses``, default every bus),
one copy per bus with ``msg.channel`` the bus's name, and the scenario's ``buses``
section adds what happens to a bus (docs/replay.md):

.. code-block:: yaml

    buses:
      A:
        cut: {start_s: 2.0, end_s: 4.0}    # nothing on A meanwhile (a cut wire)
        delay_s: 0.0002                     # A's copies this much after the frame's time
      B:
        babble: {start_s: 1.0, end_s: 1.5, id: 0x001, rate_hz: 5000}

``cut`` (one interval or a list) drops every frame of the bus within
``[start_s, end_s)`` (scenario time, from cycle 0); ``babble`` is a node flooding
the bus with frames of ``id`` (8 bytes of 0xFF) at ``rate_hz``; ``delay_s`` is the
bus's skew. A log written by ``quadvote simulate`` puts each bus on its log channel
(:func:`log_channel`): BLF and ASC channel numbers, candump interface names.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import can
from cantools.database.can import Database

from gateway.core.redundancy import BusPlan
from gateway.errors import ConfigError
from gateway.files.config import BusConfig, GatewayConfig
from gateway.files.schema import Section


@dataclass(frozen=True)
class BusFaults:
    """What the scenario does to one bus."""

    name: str
    cuts: tuple[tuple[float, float], ...] = ()
    delay_s: float = 0.0
    babble: tuple[float, float, int, float] | None = None  # start_s, end_s, id, rate_hz

    def cut_at(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.cuts)


def _interval(s: Section, duration: float) -> tuple[float, float]:
    a = s.number("start_s", 0.0, ge=0)
    b = s.number("end_s", duration, gt=a)
    return a, b


def parse_bus_faults(top: Section, duration: float) -> tuple[BusFaults, ...]:
    """The scenario's ``buses``: bus name -> ``cut``, ``delay_s``, ``babble``."""
    if top.raw("buses", None) is None:
        return ()
    buses = top.section("buses")
    out = []
    for name in list(buses.data):
        s = buses.section(str(name))
        cuts: list[tuple[float, float]] = []
        raw = s.raw("cut", None)
        for j, item in enumerate(raw if isinstance(raw, list) else [] if raw is None else [raw]):
            c = Section(item, f"{s.key_path('cut')}[{j}]", top.source)
            cuts.append(_interval(c, duration))
            c.done()
        delay = s.number("delay_s", 0.0, ge=0, lt=1.0)
        babble = None
        if s.raw("babble", None) is not None:
            b = s.section("babble")
            a, z = _interval(b, duration)
            frame_id = b.integer("id", 0x001, ge=0, le=0x7FF)
            rate = b.number("rate_hz", 5000.0, gt=0, le=100_000)
            b.done()
            babble = (a, z, frame_id, rate)
        s.done()
        out.append(BusFaults(str(name), tuple(cuts), delay, babble))
    buses.done()
    return tuple(out)


class BusFanout:
    """Copies each cycle's frames onto the config's buses and adds the babble."""

    def __init__(
        self, faults: Sequence[BusFaults], config: GatewayConfig, db: Database, source: str
    ) -> None:
        names = config.bus_names
        for f in faults:
            if f.name not in names:
                raise ConfigError(
                    f"{source}: buses.{f.name}: no bus of that name in the config "
                    f"(buses: {', '.join(names)})"
                )
        self.names = names
        self.by_name = {f.name: f for f in faults}
        self.faults = [self.by_name.get(n, BusFaults(n)) for n in names]
        self.accept = BusPlan.of(config, db).accept

    def copies(
        self, frames: list[tuple[can.Message, float]], t0: float, period: float, start_s: float
    ) -> list[tuple[can.Message, float]]:
        """The cycle's frames (sent from ``t0``) on each bus, and its babble frames."""
        out: list[tuple[can.Message, float]] = []
        for msg, t in frames:
            key = msg.arbitration_id | (0x80000000 if msg.is_extended_id else 0)
            mask = self.accept.get(key, -1)
            for i, f in enumerate(self.faults):
                if not (mask >> i) & 1 or f.cut_at(t - start_s):
                    continue
                out.append((_copy(msg, f.name), t + f.delay_s))
        for f in self.faults:
            if f.babble is None:
                continue
            a, z, frame_id, rate = f.babble
            lo, hi = max(a, t0 - start_s), min(z, t0 - start_s + period)
            first = math.ceil(lo * rate - 1e-9)
            k = first
            while k / rate < hi:
                if not f.cut_at(k / rate):
                    flood = can.Message(
                        arbitration_id=frame_id, is_extended_id=False, data=b"\xff" * 8,
                        channel=f.name, check=False,
                    )  # fmt: skip
                    out.append((flood, start_s + k / rate))
                k += 1
        return out


def _copy(msg: can.Message, channel: str) -> can.Message:
    out: can.Message = can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_fd=msg.is_fd,
        dlc=msg.dlc,
        data=bytes(msg.data),
        channel=channel,
        check=False,
    )
    return out


def log_channel(bus: BusConfig, fmt: str) -> str | int:
    """The channel a log of ``fmt`` writes bus ``bus``'s frames on: its first numeric log
    channel (as python-can counts them, from 0) for BLF and ASC, its first name for candump."""
    channels = bus.log_channels
    if fmt == "log":
        return next((c for c in channels if not c.isdigit()), str(bus.channel))
    number = next((c for c in channels if c.isdigit()), None)
    if number is None or int(number) < 1:
        raise ConfigError(
            f"bus {bus.name}: a {fmt.upper()} log numbers its channels: give the bus a "
            "numeric log_channel (1, 2 ...)"
        )
    return int(number) - 1
