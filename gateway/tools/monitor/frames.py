"""What the gateway sends, decoded as a receiver on the bus decodes it: the monitor's input.

The gateway's encoders (:mod:`gateway.canbus.codec`) go from the voter's outputs to
frames; this goes back, from the same config and DBC, role by role of the role
table (:mod:`gateway.voter.roles`) and of the status roles
(:data:`gateway.files.config.STATUS_ROLES`): an output frame becomes, per role
and lane, the value it carries (None for a role the frame has no signal for); a
heartbeat or health frame, its counters by role; an E2E status page, the sensor
it speaks of and its counts per reason.

Nothing here raises for a frame off the bus: a payload of the wrong length or
that does not decode is counted by the caller (:class:`Undecodable`), never an
exception in the view.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from cantools.database.can import Database, Message

from gateway.canbus.codec import values_decoder
from gateway.canbus.dbc import find_message, find_signal, frame_key
from gateway.files.config import GatewayConfig

#: one output field: (role name, lane 0..3 or None)
Field = tuple[str, int | None]


class Undecodable(Exception):
    """A frame of a known id that does not decode: its length, or its payload."""

    def __init__(self, why: str) -> None:
        super().__init__(why)
        self.why = why  # "length" or "payload"


@dataclass(frozen=True)
class _Plan:
    message: Message
    fields: tuple[Any, ...]  # what each decoded value is (a Field, a status role ...)
    unpack: Callable[[bytes], Sequence[Any]]

    def decode(self, data: bytes | bytearray | None) -> dict[Any, Any]:
        if data is None or len(data) != self.message.length:
            raise Undecodable("length")
        try:
            values = self.unpack(bytes(data))
        except Exception as exc:  # cantools raises DecodeError, ValueError, bitstruct errors
            raise Undecodable("payload") from exc
        return dict(zip(self.fields, values, strict=True))


def _plan(message: Message, fields: Sequence[Any], names: Sequence[str]) -> _Plan:
    unpack, _fast = values_decoder(message, tuple(names))
    return _Plan(message, tuple(fields), unpack)


@dataclass(frozen=True)
class Decoded:
    """One frame the monitor understood: what kind, for which variable (or page)."""

    kind: str  # "output", "heartbeat", "health", "e2e"
    index: int  # the variable (output), 0 (status), the page's variable (e2e)
    values: dict[Any, Any]
    lane: int | None = None  # e2e: the page's lane


class FrameDecoder:
    """Decodes the gateway's own frames of a config: outputs, status, E2E status pages.

    Every (role, lane) of the role table an output message has a signal for is
    decoded (the config's names: ``output.signals``); the status messages by
    the roles their signals carry.
    """

    def __init__(self, config: GatewayConfig, db: Database) -> None:
        self._plans: dict[int, tuple[str, int, _Plan]] = {}
        self.units: list[str] = []
        self.carried: list[frozenset[Field]] = []  # per variable: the fields its frame has
        for v, var in enumerate(config.variables):
            msg = db.get_message_by_name(var.output.message)
            fields, names = [], []
            for wanted in var.output.signals:
                sig = find_signal(msg, wanted.name)
                if sig is not None:
                    fields.append((wanted.role, wanted.lane))
                    names.append(sig.name)
            voted = find_signal(msg, next(s.name for s in var.output.signals if s.role == "voted"))
            self.units.append((voted.unit or "") if voted is not None else "")
            self.carried.append(frozenset(fields))
            key = frame_key(msg.frame_id, msg.is_extended_frame)
            self._plans[key] = ("output", v, _plan(msg, fields, names))
        for kind, st in (("heartbeat", config.status), ("health", config.health)):
            if st is None:
                continue
            msg = db.get_message_by_name(st.message)
            roles, names = [], []
            for spec in st.signals:
                sig = find_signal(msg, spec.name)
                if sig is not None:
                    roles.append(spec.role)
                    names.append(sig.name)
            self._plans[frame_key(msg.frame_id, msg.is_extended_frame)] = (
                kind,
                0,
                _plan(msg, roles, names),
            )
        self.pages: dict[int, tuple[int, int]] = {}  # page -> (variable, lane)
        e2e = config.e2e_status
        if e2e is not None:
            page_msg = find_message(db, e2e.message)
            if page_msg is not None:
                self._e2e_plan(config, page_msg, e2e.prefix)

    def _e2e_plan(self, config: GatewayConfig, msg: Message, prefix: str) -> None:
        from gateway.canbus.e2e import E2E_PAGE_FIELDS, page_of, page_signal

        fields: list[Any] = [("page", None)]
        names = [f"{prefix}_E2EPage"]
        for v, var in enumerate(config.variables):
            for lane, sensor in enumerate(var.sensors):
                if sensor.e2e is None:
                    continue
                self.pages[page_of(v, lane)] = (v, lane)
                for f in E2E_PAGE_FIELDS:
                    fields.append((f.name, page_of(v, lane)))
                    names.append(page_signal(var.name, lane, f))
        self._plans[frame_key(msg.frame_id, msg.is_extended_frame)] = (
            "e2e",
            0,
            _plan(msg, fields, names),
        )

    def knows(self, key: int) -> bool:
        return key in self._plans

    def decode(self, key: int, data: bytes | bytearray | None) -> Decoded:
        """The frame of ``key`` (:func:`~gateway.canbus.dbc.frame_key`); raises
        :class:`Undecodable`, KeyError for an id that is not the gateway's."""
        kind, index, plan = self._plans[key]
        values = plan.decode(data)
        if kind != "e2e":
            return Decoded(kind, index, values)
        page = values[("page", None)]
        where = self.pages.get(int(page)) if page is not None else None
        if where is None:
            raise Undecodable("payload")
        v, lane = where
        counts = {name: x for (name, p), x in values.items() if p == page and x is not None}
        return Decoded(kind, v, counts, lane)
