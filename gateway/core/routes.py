"""Frames in: what each input frame id feeds, built once from the config and the DBC.

A received frame costs :meth:`gateway.core.pipeline.Pipeline.feed` one dict lookup by
(id, id type) and one decode of exactly the signals its :class:`Route` names (values,
validities, Reset levels, inhibit conditions, an alive counter), so everything about an
input id is worked out here, at construction, and never per frame. The output side's
E2E protectors are built here as well, from the config's output messages.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from cantools.database.can import Database

from gateway.canbus import codec
from gateway.canbus.dbc import frame_key
from gateway.canbus.e2e import E2EChecker, E2EProtector
from gateway.canbus.e2e_profile import e2e_profile
from gateway.errors import ConfigError
from gateway.files.config import E2EConfig, GatewayConfig

#: linux/can/error.h: error class bits in the arbitration id of an error frame
CAN_ERR_BUSOFF = 0x00000040
CAN_ERR_RESTARTED = 0x00000100


@dataclass(frozen=True)
class Route:
    """What one input frame id feeds. ``decode`` turns a payload into the values of the
    signals in ``fields`` (None for one a multiplexed frame does not carry); the rest
    refers to those by their index in ``fields``, and to lanes by ``4 * variable + lane``
    (the flat index of the sample table)."""

    message: Any  # cantools Message
    length: int
    fields: tuple[str, ...]  # the signals decoded
    decode: Callable[[bytes | bytearray], Sequence[Any]]  # payload -> values of ``fields``
    fast: bool  # decode is the fast path (gateway.canbus._fastpath.signal_unpacker)
    values: tuple[tuple[int, int], ...]  # (lane, field of its value)
    validities: tuple[tuple[int, int, frozenset[int]], ...]  # (lane, field, valid raws)
    resets: tuple[tuple[str, int, tuple[int, ...]], ...]  # (signal, field, variables)
    conditions: tuple[tuple[int, int], ...] = ()  # (field, reset_policy.allow_when index)
    e2e: E2EChecker | None = None  # the frame's E2E check (one sender: one checker)
    e2e_counter: int | None = None  # profile 0: the field of the alive counter


def build_routes(config: GatewayConfig, db: Database) -> dict[int, Route]:
    """Input frame key (:func:`gateway.canbus.dbc.frame_key`) -> its :class:`Route`."""
    values: dict[int, list[tuple[int, str]]] = {}
    validities: dict[int, list[tuple[int, str, frozenset[int]]]] = {}
    resets: dict[int, dict[str, list[int]]] = {}
    conditions: dict[int, list[tuple[str, int]]] = {}
    messages: dict[int, Any] = {}
    protected: dict[int, E2EConfig] = {}

    def route(name: str) -> int:
        msg = db.get_message_by_name(name)
        key = frame_key(msg.frame_id, msg.is_extended_frame)
        messages[key] = msg
        return key

    for v, var in enumerate(config.variables):
        for i, sensor in enumerate(var.sensors):
            key = route(sensor.message)
            values.setdefault(key, []).append((4 * v + i, sensor.value))
            if sensor.e2e is not None:
                protected[key] = sensor.e2e
            ref = sensor.validity
            if ref is not None:
                ok = frozenset(sensor.valid_values)
                validities.setdefault(route(ref.message), []).append((4 * v + i, ref.signal, ok))
        for r in var.reset:
            key = route(r.message)
            resets.setdefault(key, {}).setdefault(r.signal, []).append(v)
            if r.e2e is not None:
                protected[key] = r.e2e
    for c, cond in enumerate(config.reset_policy.allow_when):
        conditions.setdefault(route(cond.message), []).append((cond.signal, c))
    routes = {}
    for key, msg in messages.items():
        checker, counter = None, None
        if key in protected:
            spec = protected[key]
            profile, problems = e2e_profile(spec, msg)
            if profile is None:  # require_valid has refused it already
                raise ConfigError(f"{config.source}: {problems[0][0]}: {problems[0][1]}")
            checker = E2EChecker(profile, msg.length)
            counter = spec.counter if profile.profile == 0 else None
        # every signal this id feeds, once each, in a fixed order
        fields: dict[str, int] = {}
        for name in (
            *(name for _, name in values.get(key, ())),
            *(name for _, name, _ok in validities.get(key, ())),
            *(name for name, _ in conditions.get(key, ())),
            *resets.get(key, {}),
            *((counter,) if counter is not None else ()),
        ):
            fields.setdefault(name, len(fields))
        decode, fast = codec.values_decoder(msg, tuple(fields))
        routes[key] = Route(
            message=msg,
            length=msg.length,
            fields=tuple(fields),
            decode=decode,
            fast=fast,
            values=tuple((j, fields[name]) for j, name in values.get(key, ())),
            validities=tuple((j, fields[name], ok) for j, name, ok in validities.get(key, ())),
            resets=tuple((s, fields[s], tuple(vs)) for s, vs in resets.get(key, {}).items()),
            conditions=tuple((fields[name], c) for name, c in conditions.get(key, ())),
            e2e=checker,
            e2e_counter=fields[counter] if counter is not None else None,
        )
    return routes


def build_protectors(config: GatewayConfig, db: Database) -> dict[int, E2EProtector]:
    """Output frame id -> the protector of a variable whose output has ``e2e``."""
    out = {}
    for var in config.variables:
        spec = var.output.e2e
        if spec is None:
            continue
        msg = db.get_message_by_name(var.output.message)
        profile, problems = e2e_profile(spec, msg)
        if profile is None:
            raise ConfigError(f"{config.source}: {problems[0][0]}: {problems[0][1]}")
        out[msg.frame_id] = E2EProtector(profile, msg.length)
    return out
