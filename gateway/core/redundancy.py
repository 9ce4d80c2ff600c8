"""Redundant buses: which bus a frame came from, what is accepted from it, and dedupe.

A config with two or more buses (``bus:`` a list) has every frame tagged with the
name of the bus it came from in ``msg.channel``: the live loop's bus set tags each
frame as it is taken off its bus, a log's channels are mapped to buses by name as
the log is read (:mod:`gateway.files.logs`). :class:`Redundancy` then decides, per
frame, before the pipeline decodes it:

* **acceptance**: a sensor message is accepted from every bus, or from the buses
  its sensors name; from any other bus it is refused (counted);
* **the same frame once**: a frame whose payload equals one accepted for the same
  id from *another* bus within a period is that frame's copy: dropped (counted as
  a duplicate). So per sensor the sample is the newest frame from any bus, and a
  bus that is a little late never rewinds it (its copy of the previous frame is a
  duplicate, not an older sample);
* **E2E across buses**: the alive counter is in the payload, so a frame repeated on
  bus B after bus A is a duplicate, never a "repeated counter"; but a frame equal to
  the previous one *on its own bus* is that bus repeating itself: it goes on to the
  E2E check, which calls it a repeated counter as on a single bus.

Error frames are counted per bus (bus-off included) and go on to the pipeline.
The counts per bus (:class:`BusCounts`) feed the bus status frame and the record.
No clock and no I/O: the live loop and replay give it the same frames and times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import can
from cantools.database.can import Database

from gateway.canbus.dbc import find_message, frame_key
from gateway.core.routes import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED
from gateway.files.config import GatewayConfig

#: copies of one id kept to dedupe against (a period holds one or two per bus)
_RECENT_MAX = 8


@dataclass
class BusCounts:
    """What one bus delivered, since start."""

    frames: int = 0  # every frame taken off this bus
    accepted: int = 0  # handed on to the pipeline (error frames included)
    duplicates: int = 0  # copies of a frame already accepted from another bus
    refused: int = 0  # sensor frames from a bus their sensors do not name
    error_frames: int = 0
    bus_off: int = 0  # bus-off reports
    bus_off_now: bool = False  # reported bus-off and not heard from since
    last_t: float = -math.inf  # the newest frame's time (the caller's clock)

    def as_dict(self) -> dict[str, int]:
        return {f.name: int(getattr(self, f.name)) for f in fields(self) if f.name != "last_t"}


@dataclass(frozen=True)
class BusPlan:
    """Where each frame of a config may come from and where each frame it sends goes."""

    names: tuple[str, ...]
    #: frame key -> the buses (a bit each) a sensor message is accepted from; absent: all
    accept: dict[int, int]
    #: frame keys of the E2E-checked inputs (a repeat on one bus is their fault)
    protected: frozenset[int]
    #: frame key -> the buses (indices) an output or status frame goes on; absent: all
    send: dict[int, tuple[int, ...]]

    @classmethod
    def of(cls, config: GatewayConfig, db: Database) -> BusPlan:
        names = config.bus_names
        index = {n: i for i, n in enumerate(names)}

        def key(message: str) -> int | None:
            m = find_message(db, message)
            return None if m is None else frame_key(m.frame_id, m.is_extended_frame)

        accept: dict[int, int] = {}
        protected: set[int] = set()
        for var in config.variables:
            for s in var.sensors:
                messages = [s.message] + ([] if s.validity is None else [s.validity.message])
                for message in messages:
                    k = key(message)
                    if k is None:
                        continue
                    if s.e2e is not None and message == s.message:
                        protected.add(k)
                    if s.buses is not None:
                        accept[k] = sum(1 << index[n] for n in s.buses)
        send: dict[int, tuple[int, ...]] = {}

        def route(message: str, buses: tuple[str, ...] | None) -> None:
            k = key(message)
            if k is not None and buses is not None:
                send[k] = tuple(index[n] for n in buses)

        for var in config.variables:
            route(var.output.message, var.output.buses)
        for st in config.status_messages:
            route(st.message, st.buses)
        home = config.status.buses if config.status is not None else None
        for page in (config.e2e_status, config.bus_status):
            if page is not None:
                route(page.message, home)
        return cls(names, accept, frozenset(protected), send)

    def targets(self, msg: can.Message) -> tuple[int, ...] | None:
        """The buses ``msg`` is sent on; None: every bus."""
        return self.send.get(
            msg.arbitration_id | 0x80000000 if msg.is_extended_id else msg.arbitration_id
        )


class Redundancy:
    """Acceptance and dedupe of the frames of several buses (see the module docstring)."""

    def __init__(self, plan: BusPlan, period_s: float) -> None:
        self.plan = plan
        self.period_s = period_s
        self.index = {n: i for i, n in enumerate(plan.names)}
        self.counts = [BusCounts() for _ in plan.names]
        self.unknown_bus = 0  # frames tagged with no bus of the config (dropped)
        #: frame key -> the copies accepted within a period: [payload, t, bus]
        self._recent: dict[int, list[tuple[bytes, float, int]]] = {}
        #: per bus, frame key -> the newest payload of a protected id on that bus
        self._last_on: list[dict[int, bytes]] = [{} for _ in plan.names]

    def admit(self, msg: can.Message, t: float) -> bool:
        """Count ``msg`` (from the bus its ``channel`` names); whether it goes on."""
        i = self.index.get(msg.channel)  # type: ignore[arg-type]
        if i is None:
            self.unknown_bus += 1
            return False
        c = self.counts[i]
        c.frames += 1
        c.last_t = t
        if msg.is_error_frame:
            c.error_frames += 1
            c.accepted += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                c.bus_off += 1
                c.bus_off_now = True
            if msg.arbitration_id & CAN_ERR_RESTARTED:
                c.bus_off_now = False
            return True
        c.bus_off_now = False
        k = msg.arbitration_id | 0x80000000 if msg.is_extended_id else msg.arbitration_id
        mask = self.plan.accept.get(k)
        if mask is not None and not (mask >> i) & 1:
            c.refused += 1
            return False
        data = bytes(msg.data)
        protected = k in self.plan.protected
        recent = self._recent.get(k)
        if recent is None:
            recent = self._recent[k] = []
        else:
            since = t - self.period_s
            for payload, t0, bus in recent:
                if bus != i and payload == data and t0 >= since:
                    if protected and self._last_on[i].get(k) == data:
                        break  # this bus repeats its own frame: the E2E check's fault
                    c.duplicates += 1
                    if protected:
                        self._last_on[i][k] = data
                    return False
            if len(recent) >= _RECENT_MAX or (recent and recent[0][1] < since):
                recent[:] = [r for r in recent[-(_RECENT_MAX - 1) :] if r[1] >= since]
        recent.append((data, t, i))
        if protected:
            self._last_on[i][k] = data
        c.accepted += 1
        return True

    def take_over(self, old: Redundancy) -> None:
        """Continue ``old``'s counts and dedupe memory (a reload) for the buses kept by name."""
        self.unknown_bus = old.unknown_bus
        for j, name in enumerate(old.plan.names):
            i = self.index.get(name)
            if i is not None:
                self.counts[i] = old.counts[j]
                self._last_on[i] = old._last_on[j]
        if self.plan.names == old.plan.names:
            self._recent = old._recent
