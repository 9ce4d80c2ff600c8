"""The fault-injection scenario file (YAML) -> one frozen, validated :class:`ScenarioSpec`.

Read through :class:`gateway.files.schema.Section` like the gateway config: every bad
key is a one-line :class:`ConfigError` naming the file and the key path, and
unknown keys are errors. The format is documented in docs/replay.md; in short::

    duration_s: 40            # required
    rate_hz: 100              # default: the gateway config's rate
    start_s: 1700000000       # log time of cycle 0, s since 1970 (the default)
    phase_s: 0.001            # when in its cycle a sensor frame is sent
    seed: 0                   # noise and random dropouts; the same seed, the same log
    variables:
      AOA:                    # a variable of the gateway config
        truth: {kind: constant, value: 3.0}
        faults: [{kind: split, start_s: 10, end_s: 12, separation: 3.0}]
        sensors:              # 1..4 (lanes 1..4); a missing lane sends the truth
          - {offset: 0.4}
          - value: {kind: constant, value: 3.2}
            faults:
              - {kind: spike, start_s: 4.5, end_s: 4.6, value: 3.0}

Times are seconds from cycle 0, and a fault is active for the cycles ``k`` with
``round(start_s * rate) <= k < round(end_s * rate)`` (``end_s`` left out: to the
end), so every boundary falls on a whole cycle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from gateway.errors import ConfigError
from gateway.files.schema import Section
from gateway.files.yamlfile import read_yaml
from gateway.tools.simulate.buses import BusFaults, parse_bus_faults

#: log time of cycle 0 by default: 2023-11-14 22:13:20 UTC (a BLF keeps absolute times only
#: for dates after 1990, and a dated log merges with other recordings)
DEFAULT_START_S = 1_700_000_000.0

#: true-value signals and their keys (name -> (required keys, optional keys with defaults))
SIGNAL_KINDS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "constant": (("value",), {}),
    "ramp": (("from", "to", "start_s", "end_s"), {}),
    "sine": (("amplitude",), {"mean": 0.0, "frequency_hz": None, "rad_s": None, "phase_deg": 0.0}),
    "csv": (("file", "column"), {"time_column": "t"}),
}

#: sensor faults: kind -> (required keys, optional keys with defaults); all take start_s/end_s
SENSOR_FAULTS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "bias": (("value",), {}),
    "drift": ((), {"rate": None, "to": None}),
    "spike": (("value",), {}),
    "freeze": (("value",), {}),
    "stuck": ((), {}),
    "saturation": (("limit",), {}),
    "oscillation": (("amplitude",), {"frequency_hz": None, "rad_s": None}),
    "noise": (("sigma",), {}),
    "dropout": ((), {"probability": 1.0}),
    "invalid": ((), {"probability": 1.0}),
    "late": (("delay_s",), {"probability": 1.0}),
    "bad_crc": ((), {"probability": 1.0}),
    "frozen_counter": ((), {"probability": 1.0}),
}
#: faults of a whole variable
VARIABLE_FAULTS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "split": (("separation",), {"pairs": [[1, 2], [3, 4]]}),
}
#: kinds whose values are frames not sent, validity bits, times or E2E headers (not the value)
FRAME_FAULTS = frozenset({"dropout", "invalid", "late", "bad_crc", "frozen_counter"})
#: the frame faults of an E2E-protected sensor's header (gateway.canbus.codec.InputEncoder)
E2E_FAULTS = ("bad_crc", "frozen_counter")


@dataclass(frozen=True)
class SignalSpec:
    """A true value over time: ``kind`` and its numbers (``args``)."""

    kind: str
    args: Mapping[str, Any]
    key: str


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    start_s: float
    end_s: float  # math.inf: to the end
    args: Mapping[str, Any]
    key: str
    index: int  # position in its list (the seed of its random draws)


@dataclass(frozen=True)
class SensorSpec:
    lane: int  # 0..3
    value: SignalSpec | None  # None: the variable's truth
    offset: float
    faults: tuple[FaultSpec, ...]


@dataclass(frozen=True)
class VariableSpec:
    name: str
    truth: SignalSpec
    sensors: tuple[SensorSpec, ...]  # always 4, lanes 0..3
    faults: tuple[FaultSpec, ...]  # variable faults (split)
    key: str


@dataclass(frozen=True)
class ResetSpec:
    """A Reset the scenario's Reset source sends at ``at_s`` (a frame with the signal at 1,
    the next cycle's at 0), for ``variables`` (None: a source that resets every variable)."""

    at_s: float
    variables: tuple[str, ...] | None
    key: str


@dataclass(frozen=True)
class ScenarioSpec:
    source: str
    base: Path  # relative CSV files are relative to the scenario file
    duration_s: float
    rate_hz: float | None
    start_s: float
    phase_s: float
    seed: int
    variables: tuple[VariableSpec, ...]
    description: str
    resets: tuple[ResetSpec, ...] = ()
    #: what happens to each redundant bus (gateway.tools.simulate.buses)
    buses: tuple[BusFaults, ...] = ()


def load_scenario(path: str | Path) -> ScenarioSpec:
    p = Path(path)
    return parse_scenario(read_yaml(p), str(p), p.resolve().parent)


def parse_scenario(data: Any, source: str, base: Path) -> ScenarioSpec:
    top = Section(data, source=source)
    description = top.raw("description", "") or ""
    if not isinstance(description, str):
        raise top.fail("description", "must be text", description)
    duration = top.number("duration_s", gt=0, le=7 * 86400)
    rate = None if top.raw("rate_hz", None) is None else top.number("rate_hz", gt=0, le=10000)
    start = top.number("start_s", DEFAULT_START_S, ge=0)
    phase = top.number("phase_s", 0.001, ge=0)
    if rate is not None and phase >= 1.0 / rate:
        raise top.fail("phase_s", f"must be less than one period ({1.0 / rate:g} s)", phase)
    seed = top.integer("seed", 0, ge=0)
    raw_vars = top.section("variables")
    if not raw_vars.data:
        raise top.fail("variables", "must name at least one variable", raw_vars.data)
    variables = []
    for name in list(raw_vars.data):
        if not isinstance(name, str) or not name:
            raise raw_vars.fail(str(name), "must be a variable name", name)
        variables.append(_variable(raw_vars.section(name), name, duration))
    raw_vars.done()
    resets = tuple(
        _reset(Section(r, f"{top.key_path('resets')}[{j}]", source), duration)
        for j, r in enumerate(top.listing("resets", []))
    )
    buses = parse_bus_faults(top, duration)
    top.done()
    return ScenarioSpec(
        source,
        base,
        duration,
        rate,
        start,
        phase,
        seed,
        tuple(variables),
        description,
        resets,
        buses,
    )


def _reset(s: Section, duration: float) -> ResetSpec:
    at = s.number("at_s", ge=0)
    if at >= duration:
        raise s.fail("at_s", f"must be before the end of the scenario ({duration:g} s)", at)
    raw = s.raw("variables", None)
    if raw is not None and (
        not isinstance(raw, list) or not raw or not all(isinstance(n, str) and n for n in raw)
    ):
        raise s.fail("variables", "must be a list of variable names", raw)
    s.done()
    return ResetSpec(at, None if raw is None else tuple(raw), s.path)


def _variable(s: Section, name: str, duration: float) -> VariableSpec:
    truth = _signal(s.section("truth"))
    faults = tuple(
        _fault(Section(f, f"{s.key_path('faults')}[{j}]", s.source), VARIABLE_FAULTS, j, duration)
        for j, f in enumerate(s.listing("faults", []))
    )
    raw = s.listing("sensors", [])
    if len(raw) > 4:
        raise s.fail("sensors", f"lists {len(raw)} sensors; a variable has 4 (lanes 1..4)")
    sensors = []
    for lane in range(4):
        if lane < len(raw) and raw[lane] is not None:
            sensors.append(
                _sensor(
                    Section(raw[lane], f"{s.key_path('sensors')}[{lane}]", s.source), lane, duration
                )
            )
        else:
            sensors.append(SensorSpec(lane, None, 0.0, ()))
    s.done()
    return VariableSpec(name, truth, tuple(sensors), faults, s.path)


def _sensor(s: Section, lane: int, duration: float) -> SensorSpec:
    value = _signal(s.section("value")) if s.raw("value", None) is not None else None
    offset = s.number("offset", 0.0)
    faults = tuple(
        _fault(Section(f, f"{s.key_path('faults')}[{j}]", s.source), SENSOR_FAULTS, j, duration)
        for j, f in enumerate(s.listing("faults", []))
    )
    s.done()
    return SensorSpec(lane, value, offset, faults)


def _read_args(
    s: Section, spec: tuple[tuple[str, ...], dict[str, Any]], strings: tuple[str, ...] = ()
) -> dict[str, Any]:
    required, optional = spec
    out: dict[str, Any] = {}
    for key in required:
        out[key] = s.string(key) if key in strings else s.number(key)
    for key, default in optional.items():
        if key in strings:
            out[key] = s.string(key, default)
        elif key == "pairs":
            out[key] = s.raw(key, default)
        elif default is None:
            out[key] = None if s.raw(key, None) is None else s.number(key)
        else:
            out[key] = s.number(key, default)
    return out


def _signal(s: Section) -> SignalSpec:
    kind = s.string("kind", choices=tuple(SIGNAL_KINDS))
    args = _read_args(s, SIGNAL_KINDS[kind], strings=("file", "column", "time_column"))
    if kind == "ramp" and not args["end_s"] > args["start_s"]:
        raise s.fail("end_s", "must be after start_s", args["end_s"])
    if kind == "sine":
        _one_frequency(s, args)
    s.done()
    return SignalSpec(kind, MappingProxyType(args), s.path)


def _one_frequency(s: Section, args: dict[str, Any]) -> None:
    if (args["frequency_hz"] is None) == (args["rad_s"] is None):
        raise s.fail("frequency_hz", "give exactly one of frequency_hz and rad_s")
    if args["frequency_hz"] is not None and args["frequency_hz"] <= 0:
        raise s.fail("frequency_hz", "must be greater than 0", args["frequency_hz"])
    if args["rad_s"] is not None and args["rad_s"] <= 0:
        raise s.fail("rad_s", "must be greater than 0", args["rad_s"])


def _fault(
    s: Section,
    kinds: dict[str, tuple[tuple[str, ...], dict[str, Any]]],
    index: int,
    duration: float,
) -> FaultSpec:
    kind = s.string("kind", choices=tuple(kinds))
    start = s.number("start_s", 0.0, ge=0)
    end = math.inf if s.raw("end_s", None) is None else s.number("end_s", gt=start)
    if start >= duration:
        raise s.fail("start_s", f"must be before the end of the scenario ({duration:g} s)", start)
    args = _read_args(s, kinds[kind])
    if kind == "drift":
        if (args["rate"] is None) == (args["to"] is None):
            raise s.fail("rate", "give exactly one of rate (per second) and to (value at end_s)")
        if args["to"] is not None and math.isinf(end):
            raise s.fail("to", "needs an end_s (the time the drift reaches it)")
    if kind == "oscillation":
        _one_frequency(s, args)
    for key in ("probability",):
        if key in args and not 0 < args[key] <= 1:
            raise s.fail(key, "must be in (0, 1]", args[key])
    if kind == "noise" and args["sigma"] < 0:
        raise s.fail("sigma", "must be at least 0", args["sigma"])
    if kind == "late" and args["delay_s"] <= 0:
        raise s.fail("delay_s", "must be greater than 0", args["delay_s"])
    if kind == "split":
        _check_pairs(s, args["pairs"])
        args["pairs"] = tuple(tuple(int(x) - 1 for x in pair) for pair in args["pairs"])
    s.done()
    return FaultSpec(kind, start, end, MappingProxyType(args), s.path, index)


def _check_pairs(s: Section, pairs: Any) -> None:
    ok = (
        isinstance(pairs, list)
        and len(pairs) == 2
        and all(isinstance(p, list) and len(p) == 2 for p in pairs)
        and sorted(x for p in pairs for x in p) == [1, 2, 3, 4]
    )
    if not ok:
        raise s.fail("pairs", "must be two pairs of the lanes 1..4, e.g. [[1, 2], [3, 4]]", pairs)


def check_against(spec: ScenarioSpec, names: tuple[str, ...], source: str) -> None:
    """Every scenario variable must be a variable of the gateway config."""
    for var in spec.variables:
        if var.name not in names:
            raise ConfigError(
                f"{spec.source}: variables.{var.name}: not a variable of {source} "
                f"(variables: {', '.join(names)})"
            )
    for r in spec.resets:
        for name in r.variables or ():
            if name not in names:
                raise ConfigError(
                    f"{spec.source}: {r.key}.variables: {name!r} is not a variable of {source} "
                    f"(variables: {', '.join(names)})"
                )
