"""A voted variable (``variables[i]``): its four sensors with their value, validity and
E2E signals, its output, its voter parameters and its Reset sources.

A sensor's ``validity`` is a signal of the value's message, a ``{message, signal}``
mapping (a message of its own, with its own freshness), or ``null`` (the lane is
valid whenever its value is fresh); docs/config.md has the worked examples.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from gateway.files.config.buses import read_bus_names
from gateway.files.config.e2e import E2EConfig, parse_e2e
from gateway.files.config.outputs import OutputConfig, parse_output
from gateway.files.config.reset import SignalRef, parse_reset_sources
from gateway.files.config.values import check_timeout, dbc_name
from gateway.files.paramfile import load_params, params_from_mapping
from gateway.files.schema import Section
from gateway.voter.params import Params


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
    buses: tuple[str, ...] | None = None  # accepted from these buses; None: every bus

    @property
    def form(self) -> str:
        """The validity form the config used: signal (a name in the value's message),
        mapping ({message, signal}) or none."""
        if self.validity is None:
            return "none"
        return "mapping" if self.validity.mapping else "signal"


@dataclass(frozen=True)
class VariableConfig:
    name: str
    sensors: tuple[SensorConfig, ...]  # exactly 4, lanes 1..4
    output: OutputConfig
    params: Params
    params_source: str  # the file, or "<config>: variables[i].params" when inline
    reset: tuple[SignalRef, ...]
    key: str


def _validity(s: Section, message: str) -> ValidityRef | None:
    """``validity``: a signal of the value's message, a ``{message, signal, shared}``
    mapping, or null (left out: the same) for a lane without a validity signal."""
    value = s.raw("validity", None)
    key = s.key_path("validity")
    if value is None:
        return None
    if isinstance(value, str):
        return ValidityRef(message, dbc_name(s, "validity"), False, False, key)
    if not isinstance(value, Mapping):
        raise s.fail(
            "validity",
            "must be a signal of the value's message, a {message, signal} mapping, or null",
            value,
        )
    m = Section(value, key, s.source)
    ref = ValidityRef(
        dbc_name(m, "message", message),
        dbc_name(m, "signal"),
        True,
        m.boolean("shared", False),
        key,
    )
    m.done()
    return ref


def _sensor(s: Section, default_timeout: float, rate: float, e2e: Section | None) -> SensorConfig:
    message = dbc_name(s, "message")
    value = dbc_name(s, "value")
    validity = _validity(s, message)
    protection = None
    if e2e is not None:
        prefix = value.removesuffix("_Value")
        crc = dbc_name(s, "crc", f"{prefix}_CRC")
        counter = dbc_name(s, "counter", f"{prefix}_Counter")
        data_id = None if s.raw("data_id", None) is None else s.integer("data_id", ge=0, le=0xFFFF)
        copy = Section(e2e.data, e2e.path, e2e.source)
        protection = parse_e2e(copy, prefix, False, crc, counter, data_id)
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
    buses = read_bus_names(s)
    raw_valid = s.raw("valid_values", [1])
    if (
        not isinstance(raw_valid, list)
        or not raw_valid
        or any(isinstance(v, bool) or not isinstance(v, int) for v in raw_valid)
    ):
        raise s.fail("valid_values", "must be a list of whole numbers", raw_valid)
    s.done()
    check_timeout(s, "timeout_s", timeout, rate)
    return SensorConfig(
        message, value, validity, timeout, tuple(raw_valid), s.path, protection, buses
    )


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


def parse_variable(
    s: Section, source: str, base: Path, rate: float, reset: tuple[SignalRef, ...]
) -> VariableConfig:
    name = dbc_name(s, "name")
    timeout = s.number("timeout_s", 3.0 / rate, gt=0)
    check_timeout(s, "timeout_s", timeout, rate)
    raw_sensors = s.listing("sensors")
    if len(raw_sensors) != 4:
        raise s.fail("sensors", f"must list exactly 4 sensors (got {len(raw_sensors)})")
    e2e = s.section("e2e") if s.raw("e2e", None) is not None else None
    sensors = tuple(
        _sensor(Section(item, f"{s.key_path('sensors')}[{j}]", source), timeout, rate, e2e)
        for j, item in enumerate(raw_sensors)
    )
    output = parse_output(s.section("output", {}), name)
    params, where = _params(s, source, base, rate)
    var_reset = parse_reset_sources(s, "reset", reset)
    s.raw("reset", None)
    s.done()
    return VariableConfig(name, sensors, output, params, where, var_reset, s.path)
