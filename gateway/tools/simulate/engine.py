"""The scenario simulator: sensor values, faults and frames, cycle by cycle.

Every value is a pure function of the cycle number ``k`` (time ``k / rate_hz`` from
cycle 0), computed a chunk of :data:`CHUNK` cycles at a time, so memory does not grow
with the duration and a scenario gives the same frames however it is consumed. The
order of operations for one lane is fixed (docs/replay.md):

1. the true value: the sensor's own ``value`` or else the variable's ``truth``,
   plus the sensor's ``offset``;
2. the variable's faults (a 2-by-2 split moves one pair down and the other up by
   half the separation each);
3. the sensor's faults, in the order listed, each on the result of those before it
   (``stuck`` holds the value of the cycle before it starts, ``drift ... to`` ramps
   from the value at its start);
4. the frame faults: ``dropout`` (no frame), ``invalid`` (validity bit 0), ``late``
   (the frame leaves ``delay_s`` after its time), and for an E2E-protected sensor
   ``bad_crc`` (the CRC byte inverted) and ``frozen_counter`` (the alive counter of
   the frame before: a stuck transmitter), written by the same library the gateway
   checks with (:class:`gateway.canbus.codec.InputEncoder`).

Random draws (``noise``, and ``probability`` below 1) come from numpy generators
seeded by (scenario seed, variable, lane, fault, chunk): the same seed, the same
log, byte for byte.

Frames of cycle ``k`` leave at ``start_s + k / rate_hz + phase_s``; frames of one
cycle in config order (variable, then the sensor messages of lanes 1..4).
"""

from __future__ import annotations

import heapq
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, ClassVar

import can
import numpy as np

from gateway.errors import ConfigError, InputError
from gateway.files.csvio import csv_number
from gateway.tools.simulate.buses import BusFanout
from gateway.tools.simulate.spec import (
    E2E_FAULTS,
    FRAME_FAULTS,
    FaultSpec,
    ScenarioSpec,
    SignalSpec,
    VariableSpec,
    check_against,
)

#: cycles computed at once
CHUNK = 1000
#: the E2E fault of a lane's frame by code (0: none)
_E2E_NAMES = ("", *E2E_FAULTS)


@dataclass(frozen=True)
class TruthRow:
    """The ground truth of one variable in one cycle."""

    k: int
    t: float  # seconds from cycle 0
    variable: str
    truth: float  # the variable's true value
    values: tuple[float, ...]  # what each lane's sensor measured (4), before frame faults
    sent: tuple[bool, ...]  # a frame carrying the lane left (no dropout)
    valid: tuple[bool, ...]  # the validity bit sent
    faults: tuple[str, ...]  # per lane: the active fault kinds joined by "+", "" if none


class _Csv:
    """A true value read from a CSV column, linearly interpolated (the ends held)."""

    cache: ClassVar[dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]]] = {}

    @classmethod
    def load(cls, spec: ScenarioSpec, sig: SignalSpec) -> tuple[np.ndarray, np.ndarray]:
        import csv

        path = spec.base / sig.args["file"]
        key = (str(path), sig.args["time_column"], sig.args["column"])
        if key in cls.cache:
            return cls.cache[key]
        from gateway.files.bounded import TABLE_MAX_BYTES, read_bounded

        data = read_bounded(path, TABLE_MAX_BYTES, ConfigError, "CSV file")
        try:
            rows = list(csv.reader(io.StringIO(data.decode("utf-8-sig"), newline="")))
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{spec.source}: {sig.key}.file: cannot read {path}: {exc}") from None
        if not rows:
            raise ConfigError(f"{spec.source}: {sig.key}.file: {path} is empty")
        head = [h.strip() for h in rows[0]]
        for col in (sig.args["time_column"], sig.args["column"]):
            if col not in head:
                raise ConfigError(
                    f"{spec.source}: {sig.key}: {path} has no column {col!r} "
                    f"(columns: {', '.join(head)})"
                )
        it, iv = head.index(sig.args["time_column"]), head.index(sig.args["column"])
        ts, vs = [], []
        for n, row in enumerate(rows[1:], 2):
            if not row:
                continue
            try:
                ts.append(csv_number(row[it]))
                vs.append(csv_number(row[iv]))
            except (ValueError, IndexError):
                raise ConfigError(f"{path}:{n}: not a number in {sig.args['column']!r}") from None
        t, v = np.array(ts), np.array(vs)
        if t.size == 0 or np.any(np.diff(t) <= 0):
            raise ConfigError(f"{path}: column {sig.args['time_column']!r} must increase")
        cls.cache[key] = (t, v)
        return t, v


def _omega(args: Any) -> float:
    if args.get("rad_s") is not None:
        return float(args["rad_s"])
    return 2.0 * math.pi * float(args["frequency_hz"])


def _cycles(fault: FaultSpec, rate: float) -> tuple[int, float]:
    k0 = round(fault.start_s * rate)
    k1 = math.inf if math.isinf(fault.end_s) else round(fault.end_s * rate)
    return k0, k1


class Simulation:
    """A scenario on a gateway config: frames as ``(can.Message, t)``, and the ground truth.

    ``config``/``db``: the gateway config and its DBC (the frames are encoded with
    :class:`gateway.canbus.codec.InputEncoder`). Each iteration of :meth:`frames` or
    :meth:`cycles` starts again from cycle 0.
    """

    def __init__(self, spec: ScenarioSpec, config: Any, db: Any) -> None:
        names = tuple(v.name for v in config.variables)
        check_against(spec, names, config.source)
        rate = spec.rate_hz if spec.rate_hz is not None else float(config.rate_hz)
        if spec.phase_s >= 1.0 / rate:
            raise ConfigError(
                f"{spec.source}: phase_s: must be less than one period ({1.0 / rate:g} s)"
            )
        self.spec = spec
        self.config = config
        self.db = db
        self.rate_hz = rate
        self.period = 1.0 / rate
        self.n_cycles = round(spec.duration_s * rate)
        self.variables: tuple[VariableSpec, ...] = spec.variables
        self._var_index = [names.index(v.name) for v in spec.variables]
        #: redundant buses: each frame on every bus it goes on, the buses' faults
        self.fanout: BusFanout | None = None
        if len(config.buses) > 1:
            self.fanout = BusFanout(spec.buses, config, db, spec.source)
        elif spec.buses:
            raise ConfigError(
                f"{spec.source}: buses: needs a config with two or more buses "
                f"({config.source} has one)"
            )
        for var in spec.variables:
            for sig in [var.truth] + [s.value for s in var.sensors if s.value is not None]:
                if sig.kind == "csv":
                    _Csv.load(spec, sig)
            _check_e2e_faults(spec, var, config)
        #: cycle -> the Reset frames that leave in it (a source's 0, then 1, then 0)
        self._reset_frames = reset_frames(spec, config, db, rate)

    # -- values ---------------------------------------------------------------------
    def _signal(self, sig: SignalSpec, k: np.ndarray) -> np.ndarray:
        a = sig.args
        if sig.kind == "constant":
            return np.full(k.shape, float(a["value"]))
        t = k / self.rate_hz
        if sig.kind == "ramp":
            return np.interp(t, [a["start_s"], a["end_s"]], [a["from"], a["to"]])
        if sig.kind == "sine":
            return a["mean"] + a["amplitude"] * np.sin(_omega(a) * t + math.radians(a["phase_deg"]))
        tt, vv = _Csv.load(self.spec, sig)
        return np.interp(t, tt, vv)

    def _draw(self, v: int, lane: int, fault: FaultSpec, k: np.ndarray, normal: bool) -> np.ndarray:
        """Per-cycle random numbers of one fault, the same for a cycle however chunked."""
        out = np.empty(k.shape)
        chunks = k // CHUNK
        for c in np.unique(chunks).tolist():
            rng = np.random.default_rng([self.spec.seed, v, lane, fault.index, int(c)])
            block = rng.standard_normal(CHUNK) if normal else rng.random(CHUNK)
            sel = chunks == c
            out[sel] = block[k[sel] - c * CHUNK]
        return out

    def _lane(self, v: int, lane: int, k: np.ndarray, upto: int | None = None) -> np.ndarray:
        """Lane ``lane`` of scenario variable ``v`` at cycles ``k`` (steps 1..3), with only the
        sensor faults before index ``upto`` when given."""
        var = self.variables[v]
        sensor = var.sensors[lane]
        x = self._signal(sensor.value or var.truth, k)
        if sensor.offset:
            x = x + sensor.offset
        for f in var.faults:  # split
            k0, k1 = _cycles(f, self.rate_hz)
            m = (k >= k0) & (k < k1)
            if m.any():
                low, _ = f.args["pairs"]
                half = f.args["separation"] / 2.0
                x[m] += -half if lane in low else half
        faults = sensor.faults if upto is None else sensor.faults[:upto]
        for j, f in enumerate(faults):
            if f.kind in FRAME_FAULTS:
                continue
            k0, k1 = _cycles(f, self.rate_hz)
            m = (k >= k0) & (k < k1)
            if not m.any():
                continue
            a = f.args
            if f.kind == "bias" or f.kind == "spike":
                x[m] += a["value"]
            elif f.kind == "drift":
                if a["rate"] is not None:
                    x[m] += a["rate"] * (k[m] - k0) / self.rate_hz
                else:
                    x0 = float(self._lane(v, lane, np.array([k0]), j)[0])
                    x[m] = x[m] + (a["to"] - x0) * (k[m] - k0) / (k1 - k0)
            elif f.kind == "freeze":
                x[m] = a["value"]
            elif f.kind == "stuck":
                x[m] = float(self._lane(v, lane, np.array([max(k0 - 1, 0)]), j)[0])
            elif f.kind == "saturation":
                x[m] = a["limit"]
            elif f.kind == "oscillation":
                x[m] += a["amplitude"] * np.sin(_omega(a) * (k[m] - k0) / self.rate_hz)
            elif f.kind == "noise":
                x[m] += a["sigma"] * self._draw(v, lane, f, k[m], normal=True)
        return x

    def _frame_faults(
        self, v: int, lane: int, k: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(sent, valid, delay_s, E2E fault: index into ("",) + E2E_FAULTS) of a lane at
        cycles ``k``."""
        sent = np.ones(k.shape, dtype=bool)
        valid = np.ones(k.shape, dtype=bool)
        delay = np.zeros(k.shape)
        e2e = np.zeros(k.shape, dtype=np.int8)
        for f in self.variables[v].sensors[lane].faults:
            if f.kind not in FRAME_FAULTS:
                continue
            k0, k1 = _cycles(f, self.rate_hz)
            m = (k >= k0) & (k < k1)
            p = f.args["probability"]
            if p < 1.0 and m.any():
                m &= self._draw(v, lane, f, k, normal=False) < p
            if f.kind == "dropout":
                sent &= ~m
            elif f.kind == "invalid":
                valid &= ~m
            elif f.kind in E2E_FAULTS:
                e2e[m] = E2E_FAULTS.index(f.kind) + 1
            else:
                delay = np.where(m, np.maximum(delay, f.args["delay_s"]), delay)
        return sent, valid, delay, e2e

    def _active(self, v: int, lane: int, k0: int, k1: int) -> list[list[str]]:
        """The fault kinds active on a lane, per cycle of [k0, k1)."""
        out: list[list[str]] = [[] for _ in range(k1 - k0)]
        var = self.variables[v]
        for f in (*var.faults, *var.sensors[lane].faults):
            a, b = _cycles(f, self.rate_hz)
            for k in range(max(a, k0), int(min(b, k1))):
                out[k - k0].append(f.kind)
        return out

    # -- cycles -----------------------------------------------------------------------
    def cycles(
        self,
    ) -> Iterator[tuple[int, float, list[tuple[can.Message, float]], list[TruthRow]]]:
        """Per cycle: (k, t from cycle 0, frames with their log times, ground truth rows)."""
        from gateway.canbus.codec import InputEncoder

        encoder = InputEncoder(self.config, self.db)
        frame_lanes = [encoder.frame_lanes(v) for v in self._var_index]
        spec = self.spec
        for c0 in range(0, self.n_cycles, CHUNK):
            c1 = min(c0 + CHUNK, self.n_cycles)
            k = np.arange(c0, c1)
            per_var = []
            for v, var in enumerate(self.variables):
                x = np.stack([self._lane(v, i, k) for i in range(4)], axis=1)
                ff = [self._frame_faults(v, i, k) for i in range(4)]
                sent = np.stack([f[0] for f in ff], axis=1)
                valid = np.stack([f[1] for f in ff], axis=1)
                delay = np.stack([f[2] for f in ff], axis=1)
                e2e = np.stack([f[3] for f in ff], axis=1)
                truth = self._signal(var.truth, k)
                active = [self._active(v, i, c0, c1) for i in range(4)]
                per_var.append((x, sent, valid, delay, e2e, truth, active))
            for j in range(c1 - c0):
                kk = c0 + j
                tk = kk / self.rate_hz
                t_send = spec.start_s + tk + spec.phase_s
                frames: list[tuple[can.Message, float]] = []
                rows: list[TruthRow] = []
                for ident, ext, data in self._reset_frames.get(kk, ()):
                    msg = can.Message(arbitration_id=ident, is_extended_id=ext, data=data)
                    frames.append((msg, t_send))
                for v, var in enumerate(self.variables):
                    x, sent, valid, delay, e2e, truth, active = per_var[v]
                    xs = x[j].tolist()
                    faults = [_E2E_NAMES[c] for c in e2e[j].tolist()] if e2e[j].any() else None
                    try:
                        encoded = encoder.encode(
                            self._var_index[v], xs, valid[j].tolist(), e2e_faults=faults
                        )
                    except InputError as exc:
                        raise InputError(f"{spec.source}: t={tk:.3f} s: {exc}") from None
                    # the lanes whose value or validity each frame carries (lanes may share
                    # a frame; a validity may have a frame of its own)
                    for frame, lanes in zip(encoded, frame_lanes[v], strict=True):
                        if not all(sent[j, i] for i in lanes):
                            continue  # a dropout of any lane the frame carries
                        frames.append((frame, t_send + max(delay[j, i] for i in lanes)))
                    rows.append(
                        TruthRow(
                            kk,
                            tk,
                            var.name,
                            float(truth[j]),
                            tuple(xs),
                            tuple(sent[j].tolist()),
                            tuple(valid[j].tolist()),
                            tuple("+".join(active[i][j]) for i in range(4)),
                        )
                    )
                if self.fanout is not None:
                    frames = self.fanout.copies(frames, t_send, self.period, spec.start_s)
                yield kk, tk, frames, rows

    def frames(self) -> Iterator[tuple[can.Message, float]]:
        """Every sensor frame as ``(can.Message, t)`` in time order (``msg.timestamp == t``)."""
        heap: list[tuple[float, int, can.Message]] = []
        seq = 0
        for _, tk, frames, _ in self.cycles():
            now = self.spec.start_s + tk + self.spec.phase_s
            for frame, t in frames:
                frame.timestamp = t
                heapq.heappush(heap, (t, seq, frame))
                seq += 1
            while heap and heap[0][0] <= now:
                t, _, frame = heapq.heappop(heap)
                yield frame, t
        while heap:
            t, _, frame = heapq.heappop(heap)
            yield frame, t

    def reset_list(self) -> list[dict[str, Any]]:
        """The scenario's Resets with their cycles and source (the ``.faults.json``)."""
        out = []
        for r in self.spec.resets:
            source = reset_source(self.config, r, self.spec.source)
            out.append(
                {
                    "at_s": r.at_s,
                    "cycle": round(r.at_s * self.rate_hz),
                    "variables": list(r.variables) if r.variables else None,
                    "source": f"{source.message}.{source.signal}",
                }
            )
        return out

    def fault_intervals(self) -> list[dict[str, Any]]:
        """Every fault of the scenario with its cycles (the ``.faults.json`` beside the log)."""
        out = []
        for var in self.variables:
            for f in var.faults:
                out.append(self._interval(var.name, None, f))
            for sensor in var.sensors:
                for f in sensor.faults:
                    out.append(self._interval(var.name, sensor.lane + 1, f))
        return out

    def _interval(self, name: str, signal: int | None, f: FaultSpec) -> dict[str, Any]:
        k0, k1 = _cycles(f, self.rate_hz)
        k1 = self.n_cycles if math.isinf(k1) else min(int(k1), self.n_cycles)
        args = {
            key: (list(map(list, val)) if key == "pairs" else val)
            for key, val in f.args.items()
            if val is not None
        }
        if "pairs" in args:
            args["pairs"] = [[i + 1 for i in p] for p in args["pairs"]]
        return {
            "variable": name,
            "signal": signal,
            "kind": f.kind,
            "start_s": k0 / self.rate_hz,
            "end_s": k1 / self.rate_hz,
            "first_cycle": k0,
            "end_cycle": k1,
            "args": args,
        }


def _check_e2e_faults(spec: ScenarioSpec, var: VariableSpec, config: Any) -> None:
    """``bad_crc`` needs a sensor with a CRC (E2E profile 1 or 2), ``frozen_counter`` one
    whose frames the gateway checks (any E2E profile)."""
    sensors = config.variable(var.name).sensors
    for sensor in var.sensors:
        protection = sensors[sensor.lane].e2e
        for f in sensor.faults:
            if f.kind not in E2E_FAULTS:
                continue
            if protection is None or (f.kind == "bad_crc" and protection.profile == 0):
                what = "a CRC (e2e profile 1 or 2)" if f.kind == "bad_crc" else "e2e"
                raise ConfigError(
                    f"{spec.source}: {f.key}: {f.kind} needs a sensor with {what}; "
                    f"{var.name} lane {sensor.lane + 1} of {config.source} has none"
                )


#: the columns of the ground-truth CSV (docs/replay.md)
TRUTH_COLUMNS: tuple[str, ...] = (
    "t",
    "variable",
    "truth",
    *(f"x{i}" for i in range(1, 5)),
    *(f"sent{i}" for i in range(1, 5)),
    *(f"valid{i}" for i in range(1, 5)),
    *(f"faults{i}" for i in range(1, 5)),
)


def truth_line(row: TruthRow) -> str:
    cells: list[str] = [repr(row.t), row.variable, repr(row.truth)]
    cells += [repr(float(x)) for x in row.values]
    cells += ["1" if b else "0" for b in row.sent]
    cells += ["1" if b else "0" for b in row.valid]
    cells += list(row.faults)
    return ",".join(cells) + "\n"


def reset_source(config: Any, r: Any, source: str) -> Any:
    """The config's Reset source (a :class:`SignalRef`) that resets exactly ``r.variables``
    (all of them when None); a ConfigError naming the sources there are otherwise."""
    names = [v.name for v in config.variables]
    resets: dict[tuple[str, str], set[str]] = {}
    refs: dict[tuple[str, str], Any] = {}
    for var in config.variables:
        for ref in var.reset:
            resets.setdefault((ref.message, ref.signal), set()).add(var.name)
            refs[(ref.message, ref.signal)] = ref
    want = set(r.variables or names)
    for key, those in resets.items():
        if those == want:
            return refs[key]
    have = "; ".join(f"{m}.{sig}: {', '.join(sorted(v))}" for (m, sig), v in resets.items())
    raise ConfigError(
        f"{source}: {r.key}: no Reset source of {config.source} resets exactly "
        f"{', '.join(sorted(want))} (its sources: {have or 'none'})"
    )


def reset_frames(
    spec: Any, config: Any, db: Any, rate: float
) -> dict[int, list[tuple[int, bool, bytes]]]:
    """Per cycle, the Reset source frames of the scenario's Resets: each source at 0 in
    cycle 0 (a source must be seen at 0 before its edge counts), at 1 in the Reset's
    cycle, at 0 again in the next one."""
    from gateway.canbus.dbc import find_message

    out: dict[int, list[tuple[int, bool, bytes]]] = {}
    if not spec.resets:
        return out
    levels: dict[str, dict[int, set[str]]] = {}  # message -> cycle -> signals at 1
    for r in spec.resets:
        ref = reset_source(config, r, spec.source)
        if ref.e2e is not None:
            raise ConfigError(
                f"{spec.source}: {r.key}: the Reset source {ref.message}.{ref.signal} is E2E "
                "protected; the simulator does not send protected Reset frames"
            )
        k = round(r.at_s * rate)
        by_cycle = levels.setdefault(ref.message, {0: set()})
        by_cycle.setdefault(k, set()).add(ref.signal)
        by_cycle.setdefault(k + 1, set())
    for message, by_cycle in levels.items():
        m = find_message(db, message)
        if m is None:  # pragma: no cover - the config check refuses it
            raise ConfigError(f"{spec.source}: Reset message {message} is not in the DBC")
        for k, high in sorted(by_cycle.items()):
            values = {sig.name: (1 if sig.name in high else 0) for sig in m.signals}
            data = bytes(m.encode(values, strict=False))
            out.setdefault(k, []).append((m.frame_id, m.is_extended_frame, data))
    return out
