"""Where a Reset comes from and when it may act: the ``reset`` sources (top level and
per variable) and ``reset_policy`` (rate limit, inhibit conditions, the local socket).

The policies themselves are gateway.core.reset's value types; this module reads them
from the YAML.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from gateway.core.reset import Condition, LocalResetPolicy, ResetPolicy
from gateway.errors import ConfigError
from gateway.files.config.e2e import E2EConfig, parse_e2e
from gateway.files.config.values import check_timeout, dbc_name, optional_frame_id, optional_path
from gateway.files.schema import Section

if TYPE_CHECKING:
    from gateway.files.config.variables import VariableConfig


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


def _reset_ref(s: Section) -> SignalRef:
    message, signal = dbc_name(s, "message"), dbc_name(s, "signal")
    e2e = None
    if s.raw("e2e", None) is not None:
        e2e = parse_e2e(s.section("e2e"), message.removesuffix("_Data"), signal_keys=True)
    ref = SignalRef(message, signal, s.path, optional_frame_id(s), e2e)
    s.done()
    return ref


def parse_reset_sources(
    s: Section, key: str, default: tuple[SignalRef, ...]
) -> tuple[SignalRef, ...]:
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


def check_reset_sources(source: str, variables: list[VariableConfig]) -> None:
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


def parse_reset_policy(top: Section, rate: float, base: Path, names: list[str]) -> ResetPolicy:
    s = top.section("reset_policy", {})
    interval = s.number("min_interval_s", 1.0, ge=0)
    conditions = []
    for j, item in enumerate(s.listing("allow_when", [])):
        c = Section(item, f"{s.key_path('allow_when')}[{j}]", s.source)
        message, signal = dbc_name(c, "message"), dbc_name(c, "signal")
        values = c.listing("values", [1])
        if not values or any(isinstance(v, bool) or not isinstance(v, int) for v in values):
            raise c.fail("values", "must be a list of whole numbers", values)
        timeout = c.number("timeout_s", 3.0 / rate, gt=0)
        check_timeout(c, "timeout_s", timeout, rate)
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
    socket = optional_path(m, "socket", base)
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
