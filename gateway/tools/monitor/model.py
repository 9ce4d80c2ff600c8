"""The monitor's view model: frames in, what is shown out, with no clock and no I/O.

:class:`Monitor` takes every frame off the bus with its arrival time
(``feed(msg, t)``) and answers :meth:`Monitor.view` at any time ``t`` with a
frozen :class:`View`; :func:`observe` is the same as one pure function. The same
frames at the same times give the same view, so the tests drive it on virtual
time with the simulator's scenarios and the gateway's stepping core, and the
terminal, ``--once`` and ``--json`` only render what it says.

What it reads, and nothing else (no access to the daemon's process or files):

* the sensors' input frames, decoded by the gateway's own :class:`Pipeline`
  (never stepped): each lane's value, and its input validity as the gateway
  would take it at ``t`` (the validity bit, both value and validity younger
  than the lane's timeout, the E2E check);
* the output frame of each variable, role by role of the role table: voted,
  faded, quality, consolidated validities, the fault bits, split, Reset applied,
  the rolling counter (a gap in it counts missed output frames);
* the heartbeat and the health frame (the status roles), and the E2E status
  pages: the gateway's counters, its mode, and the age of its heartbeat. The
  gateway is *silent* when no heartbeat came for :data:`SILENT_PERIODS`
  heartbeat periods (``status_every`` cycles at ``rate_hz``);
* events: every change the output frames show (the roles with events: a fault
  declared or cleared, a validity lost or restored), a Reset applied, a
  gateway restart (its cycle count went back) and a silence it came back from.

A frame of an id the config does not use is counted (``unknown``); one of a
known id with the wrong length or a payload that does not decode (a wrong DBC)
is counted per message and changes nothing else.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import can
import numpy as np
from cantools.database.can import Database

from gateway.canbus.dbc import find_signal, frame_key
from gateway.canbus.e2e import REASONS
from gateway.core.pipeline import Pipeline
from gateway.files.config import GatewayConfig
from gateway.tools.monitor.frames import Decoded, FrameDecoder, Undecodable
from gateway.tools.monitor.lanes import LaneView, Reason, flag_reasons, healing, held
from gateway.voter.roles import EVENT_ROLES, FAULT_EVENTS

#: the gateway is silent after this many heartbeat periods without one
SILENT_PERIODS = 3
#: the trend's window (s) and its resolution: one point per lane per this many seconds
WINDOW_S = 20.0
TREND_STEP_S = 0.05
#: events kept (the view lists the newest first)
EVENTS_KEPT = 500


@dataclass(frozen=True)
class Event:
    """A change the frames showed, at the monitor's time ``t``."""

    t: float
    variable: str  # a variable's name, or "gateway"
    signal: int | None  # 1..4, None for a variable's (or the gateway's)
    kind: str  # a role with events, "reset", or the gateway's: "restart", "silent"
    state: str  # the role's event states, "applied", "back"
    detail: str = ""

    def words(self) -> str:
        sig = "" if self.signal is None else f" S{self.signal}"
        text = f"{self.variable}{sig} {self.kind.replace('_', ' ')} {self.state}"
        return text + (f" ({self.detail})" if self.detail else "")


@dataclass(frozen=True)
class Trend:
    """The newest :data:`WINDOW_S` seconds: per lane and for the voted value, (t, x) points
    (at most one per :data:`TREND_STEP_S`)."""

    t0: float
    t1: float
    lanes: tuple[tuple[tuple[float, float], ...], ...]
    voted: tuple[tuple[float, float], ...]

    def range(self) -> tuple[float, float]:
        """The common range of all five series (lanes comparable with each other)."""
        xs = [x for s in (*self.lanes, self.voted) for _, x in s if x == x]
        return (min(xs), max(xs)) if xs else (math.nan, math.nan)


@dataclass(frozen=True)
class VariableView:
    name: str
    unit: str
    heard: bool  # an output frame came
    age_s: float | None  # since the newest output frame
    voted: float | None
    faded: float | None
    quality: int | None
    split_suspected: bool | None
    split_confirmed: bool | None
    reset: bool  # Reset applied in the newest output frame
    reset_at: float | None  # the newest output frame that said so
    lanes: tuple[LaneView, ...]
    frames: int  # output frames received
    missed: int  # output frames the rolling counter says were not received
    trend: Trend

    @property
    def faults(self) -> tuple[str, ...]:
        """Short words for the list: the lanes out and why, the split: ``"S2 miscompare"``,
        ``"S1234 flagged"`` (lanes with the same reasons together)."""
        same: dict[str, str] = {}
        for lane in self.lanes:
            names = "+".join(r.name for r in lane.reasons if r.name not in _VARIABLE_FLAGS)
            if names:
                same[names] = same.get(names, "") + str(lane.signal)
        out = [f"S{signals} {names}" for names, signals in same.items()]
        if self.split_confirmed:
            out.append("split confirmed")
        elif self.split_suspected:
            out.append("split suspected")
        return tuple(out)


@dataclass(frozen=True)
class GatewayView:
    heard: bool  # a heartbeat came
    age_s: float | None  # since the newest heartbeat
    silent: bool  # none for SILENT_PERIODS periods (or never, that long after start)
    period_s: float | None  # the heartbeat period; None: the config sends none
    counters: dict[str, int]  # status role -> value (heartbeat, then health)
    mode: str | None  # "timer" or "frame", from the heartbeat
    health_heard: bool
    #: per protected sensor: (variable, signal 1..4, newest verdict, counts per reason)
    e2e: tuple[tuple[str, int, str, dict[str, int]], ...]
    restarts: int
    silences: int  # times it was silent and came back


@dataclass(frozen=True)
class BusView:
    """What the monitor itself took off the bus."""

    frames: int
    inputs: int
    outputs: int
    status: int
    unknown: int  # ids the config does not use
    error_frames: int
    undecodable: dict[str, int]  # message -> frames of the wrong length or undecodable

    @property
    def bad(self) -> int:
        return sum(self.undecodable.values())


@dataclass(frozen=True)
class View:
    """Everything the monitor shows at ``t``."""

    t: float
    variables: tuple[VariableView, ...]
    gateway: GatewayView
    events: tuple[Event, ...]  # newest first
    bus: BusView

    def variable(self, name: str) -> VariableView:
        return next(v for v in self.variables if v.name == name)

    def as_json(self) -> dict[str, Any]:
        """The view as JSON-able data (``--json``): the trend is left out, the rest whole."""
        doc = asdict(self)
        for var, v in zip(doc["variables"], self.variables, strict=True):
            del var["trend"]
            var["faults"] = list(v.faults)
            for lane in var["lanes"]:
                lane["value"] = None if lane["value"] != lane["value"] else lane["value"]
                lane["reasons"] = [r["name"] for r in lane["reasons"]]
        doc["gateway"]["e2e"] = [
            {"variable": n, "signal": s, "state": st, "counts": c}
            for n, s, st, c in self.gateway.e2e
        ]
        doc["bus"]["bad"] = self.bus.bad
        doc["events"] = [{**asdict(e), "text": e.words()} for e in self.events]
        return _finite(doc)


def _finite(x: Any) -> Any:
    """NaN and infinities as null: JSON has neither."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


_VARIABLE_FLAGS = frozenset(r.name for r in EVENT_ROLES if not r.lanes)
_LANE_EVENT_ROLES = tuple(r for r in EVENT_ROLES if r.lanes)
_VAR_EVENT_ROLES = tuple(r for r in EVENT_ROLES if not r.lanes)
#: the output frame at power-on, as the gateway's fault events start from: all valid
_POWER_ON: dict[tuple[str, int | None], int] = {("valid", lane): 1 for lane in range(4)}


class _Series:
    """(t, x) points of the newest window, at most one per TREND_STEP_S (the newest wins)."""

    def __init__(self) -> None:
        self.points: deque[tuple[float, float]] = deque()

    def add(self, t: float, x: float) -> None:
        pts = self.points
        if pts and int(pts[-1][0] // TREND_STEP_S) == int(t // TREND_STEP_S):
            pts[-1] = (t, x)
        else:
            pts.append((t, x))
        while pts and pts[0][0] < t - WINDOW_S:
            pts.popleft()

    def since(self, t0: float) -> tuple[tuple[float, float], ...]:
        return tuple(p for p in self.points if p[0] >= t0)


@dataclass
class _Variable:
    frames: int = 0
    missed: int = 0
    t_last: float = -math.inf
    values: dict[Any, Any] = field(default_factory=dict)
    reset_at: float | None = None
    cleared_at: list[float | None] = field(default_factory=lambda: [None] * 4)
    lanes: list[_Series] = field(default_factory=lambda: [_Series() for _ in range(4)])
    voted: _Series = field(default_factory=_Series)


class Monitor:
    """The view model of one gateway config: :meth:`feed` frames, ask :meth:`view`.

    ``start`` is the time the watching began (a gateway never heard is silent
    :data:`SILENT_PERIODS` periods after it).
    """

    def __init__(self, config: GatewayConfig, db: Database, *, start: float = 0.0) -> None:
        self.config = config
        self.names = tuple(v.name for v in config.variables)
        self.start = start
        self.pipeline = Pipeline(config, db)  # the input side only: fed, never stepped
        self.decoder = FrameDecoder(config, db)
        #: per variable, the rolling counter's modulus (0: its frame has none)
        self._counter_mod = []
        for var in config.variables:
            msg = db.get_message_by_name(var.output.message)
            sig = next((s for s in var.output.signals if s.role == "counter"), None)
            found = find_signal(msg, sig.name) if sig is not None else None
            self._counter_mod.append(1 << found.length if found is not None else 0)
        # input frames: frame key -> (message name, the variables it feeds)
        self._inputs: dict[int, tuple[str, tuple[int, ...]]] = {}
        for v, var in enumerate(config.variables):
            for s in var.sensors:
                refs = [s.message] + ([s.validity.message] if s.validity is not None else [])
                for name in refs:
                    m = db.get_message_by_name(name)
                    key = frame_key(m.frame_id, m.is_extended_frame)
                    old = self._inputs.get(key, (name, ()))[1]
                    if v not in old:
                        self._inputs[key] = (name, (*old, v))
        self._names_by_key = {
            frame_key(m.frame_id, m.is_extended_frame): m.name for m in db.messages
        }
        self._vars = [_Variable() for _ in config.variables]
        period = config.period_s * config.status_every if config.status else 0.0
        self.period_s: float | None = period if period > 0 else None
        self._hb: dict[str, int] = {}
        self._hb_t = -math.inf
        self._health: dict[str, int] = {}
        self._health_heard = False
        self._e2e: dict[tuple[int, int], dict[str, int]] = {}
        self._restarts = 0
        self._silences = self._silences_before = 0
        self._longest_silence = 0.0
        self._events: deque[Event] = deque(maxlen=EVENTS_KEPT)
        self._frames = self._n_in = self._n_out = self._n_status = 0
        self._unknown = self._error_frames = 0
        self._bad: dict[str, int] = {}

    # -- frames in ---------------------------------------------------------------------
    def feed(self, msg: can.Message, t: float) -> None:
        """One frame off the bus at ``t`` (the caller's clock); never raises for a frame."""
        t = float(t)
        self._frames += 1
        if msg.is_error_frame:
            self._error_frames += 1
            return
        if msg.is_remote_frame:
            self._unknown += 1
            return
        key = frame_key(msg.arbitration_id, msg.is_extended_id)
        inp = self._inputs.get(key)
        if inp is not None:
            self._input(inp, msg, t)
            return
        if not self.decoder.knows(key):
            self._unknown += 1
            return
        try:
            d = self.decoder.decode(key, msg.data)
        except Undecodable:
            name = self._names_by_key.get(key, f"0x{msg.arbitration_id:X}")
            self._bad[name] = self._bad.get(name, 0) + 1
            return
        if d.kind == "output":
            self._n_out += 1
            self._output(d, t)
        else:
            self._n_status += 1
            self._status(d, t)

    def _input(self, inp: tuple[str, tuple[int, ...]], msg: can.Message, t: float) -> None:
        p = self.pipeline
        st = p.stats
        before = st.bad_length + st.undecodable
        p.feed(msg, t)
        if st.bad_length + st.undecodable != before:
            name = inp[0]
            self._bad[name] = self._bad.get(name, 0) + 1
            return
        self._n_in += 1
        for v in inp[1]:
            row = p.values[v]
            for lane in range(4):
                self._vars[v].lanes[lane].add(t, float(row[lane]))

    def _output(self, d: Decoded, t: float) -> None:
        var = self._vars[d.index]
        name = self.names[d.index]
        prev = var.values if var.frames else _POWER_ON
        cur = d.values
        mod = self._counter_mod[d.index]
        c_new, c_old = cur.get(("counter", None)), var.values.get(("counter", None))
        if mod and var.frames and c_new is not None and c_old is not None:
            var.missed += (int(c_new) - int(c_old) - 1) % mod
        detail = "" if var.frames else "first output frame"
        for role in _LANE_EVENT_ROLES:
            for lane in range(4):
                a, b = cur.get((role.name, lane)), prev.get((role.name, lane), 0)
                if a is None or bool(a) == bool(b):
                    continue
                assert role.events is not None
                state = role.events[0] if a else role.events[1]
                if state is None:  # a role with one event (a restart): nothing on its end
                    continue
                self._events.append(Event(t, name, lane + 1, role.name, state, detail))
                if role.events == FAULT_EVENTS and not a:
                    var.cleared_at[lane] = t
        for role in _VAR_EVENT_ROLES:
            a, b = cur.get((role.name, None)), prev.get((role.name, None), 0)
            if a is not None and bool(a) != bool(b):
                assert role.events is not None
                state = role.events[0] if a else role.events[1]
                if state is not None:  # a role with one event (a restart): nothing on its end
                    self._events.append(Event(t, name, None, role.name, state, detail))
        if cur.get(("reset", None)):
            var.reset_at = t
            self._events.append(Event(t, name, None, "reset", "applied"))
        var.values = cur
        var.frames += 1
        var.t_last = t
        voted = cur.get(("voted", None))
        var.voted.add(t, float(voted) if voted is not None else math.nan)

    def _status(self, d: Decoded, t: float) -> None:
        if d.kind == "heartbeat":
            if self.period_s is not None and self._hb_t > -math.inf:
                gap = t - self._hb_t
                if gap > SILENT_PERIODS * self.period_s:
                    self._silences += 1
                    self._longest_silence = max(self._longest_silence, gap)
                    detail = f"silent {gap:.2f} s"
                    last = self._events[-1] if self._events else None
                    if last is not None and last.kind == "heartbeat" and last.state == "back":
                        # silences one after the other (a loaded machine): one line that
                        # counts them, not a list that pushes the faults off the screen
                        self._events.pop()
                        detail += (
                            f"; {self._silences - self._silences_before} silences in a row, "
                            f"longest {self._longest_silence:.2f} s"
                        )
                    else:
                        self._silences_before = self._silences - 1
                        self._longest_silence = gap
                    self._events.append(Event(t, "gateway", None, "heartbeat", "back", detail))
            old = self._hb.get("cycles")
            new = d.values.get("cycles")
            if old is not None and new is not None and int(new) < int(old):
                mod = 1 << 16
                if (int(old) - int(new)) < mod // 2:  # not a wrap: counted from 0 again
                    self._restarts += 1
                    self._events.append(
                        Event(t, "gateway", None, "restart", "seen", f"cycles {old} -> {new}")
                    )
            self._hb = {k: int(x) for k, x in d.values.items() if x is not None}
            self._hb_t = t
        elif d.kind == "health":
            self._health = {k: int(x) for k, x in d.values.items() if x is not None}
            self._health_heard = True
        elif d.lane is not None:
            self._e2e[d.index, d.lane] = {k: int(x) for k, x in d.values.items()}

    # -- what is shown -----------------------------------------------------------------
    def view(self, t: float) -> View:
        """What the monitor shows at ``t`` (no later than the newest frame fed, or after)."""
        t = float(t)
        p = self.pipeline
        alive = ((t - p.t_last) <= p.timeout) & ((t - p.t_valid) <= p.timeout)
        e2e_ok = p.e2e_verdict == 0
        valid_in = p.validity & alive & e2e_ok
        variables = tuple(
            self._variable(v, t, valid_in, alive, e2e_ok) for v in range(len(self.names))
        )
        events = list(reversed(self._events))
        gw = self._gateway(t)
        if gw.silent:
            since = self._hb_t if gw.heard else self.start
            detail = f"no heartbeat for {t - since:.2f} s" if gw.heard else "no heartbeat yet"
            events.insert(0, Event(t, "gateway", None, "heartbeat", "silent", detail))
        bus = BusView(
            self._frames,
            self._n_in,
            self._n_out,
            self._n_status,
            self._unknown,
            self._error_frames,
            dict(sorted(self._bad.items())),
        )
        return View(t, variables, gw, tuple(events), bus)

    def _variable(
        self, v: int, t: float, valid_in: np.ndarray, alive: np.ndarray, e2e_ok: np.ndarray
    ) -> VariableView:
        var = self._vars[v]
        cur = var.values
        heard = var.frames > 0
        p = self.pipeline

        def bit(role: str, lane: int | None) -> bool | None:
            x = cur.get((role, lane))
            return None if x is None else bool(x)

        split = bool(bit("split_suspected", None)) or bool(bit("split_confirmed", None))
        heal_s = self.config.variables[v].params.consolidation.healing_s
        lanes = []
        for i in range(4):
            never = math.isinf(p.t_last[v, i])
            input_valid = None if never else bool(valid_in[v, i])
            valid = bit("valid", i)
            reasons = flag_reasons(bit, i) if heard else []
            cleared = var.cleared_at[i]
            back = "" if cleared is None else f"back at {cleared + heal_s:.2f} s"
            extra = [healing(reasons, valid, back)]
            if not alive[v, i]:
                why = "timed out"
            elif not e2e_ok[v, i]:
                why = f"E2E {REASONS[int(p.e2e_verdict[v, i])]}"
            else:
                why = "validity bit 0"
            extra.append(held(input_valid, why) if not never else None)
            reasons += [r for r in extra if r is not None]
            voted = bool(valid) and not bit("inst", i) and not split
            value = float(p.values[v, i])
            lanes.append(LaneView(i + 1, value, voted, tuple(reasons), input_valid, valid))
        t0 = max(t - WINDOW_S, self.start)

        def num(role: str) -> float | None:
            x = cur.get((role, None))
            return None if x is None else float(x)

        quality = cur.get(("quality", None))
        return VariableView(
            name=self.names[v],
            unit=self.decoder.units[v],
            heard=heard,
            age_s=t - var.t_last if heard else None,
            voted=num("voted"),
            faded=num("faded"),
            quality=None if quality is None else int(quality),
            split_suspected=bit("split_suspected", None),
            split_confirmed=bit("split_confirmed", None),
            reset=bool(bit("reset", None)),
            reset_at=var.reset_at,
            lanes=tuple(lanes),
            frames=var.frames,
            missed=var.missed,
            trend=Trend(t0, t, tuple(s.since(t0) for s in var.lanes), var.voted.since(t0)),
        )

    def _gateway(self, t: float) -> GatewayView:
        heard = self._hb_t > -math.inf
        period = self.period_s
        since = self._hb_t if heard else self.start
        silent = period is not None and bool(t - since > SILENT_PERIODS * period)
        counters = {**self._hb, **self._health}
        mode = None
        if "mode" in self._hb:
            mode = "frame" if self._hb["mode"] else "timer"
        e2e = []
        for (v, lane), counts in sorted(self._e2e.items()):
            state = counts.get("state")
            verdict = (
                REASONS[state]
                if state is not None and 0 <= state < len(REASONS)
                else "not received"
            )
            per_reason = {k: x for k, x in counts.items() if k != "state"}
            e2e.append((self.names[v], lane + 1, verdict, per_reason))
        return GatewayView(
            heard=heard,
            age_s=t - self._hb_t if heard else None,
            silent=silent,
            period_s=period,
            counters=counters,
            mode=mode,
            health_heard=self._health_heard,
            e2e=tuple(e2e),
            restarts=self._restarts,
            silences=self._silences,
        )


def observe(
    config: GatewayConfig,
    db: Database,
    frames: Iterable[tuple[can.Message, float]],
    at: float,
    *,
    start: float = 0.0,
) -> View:
    """The view at ``at`` of the frames (time order, each with its arrival time): the view
    model as one pure function."""
    m = Monitor(config, db, start=start)
    for msg, t in frames:
        if t > at:
            break
        m.feed(msg, t)
    return m.view(at)


__all__ = ["BusView", "Event", "GatewayView", "Monitor", "Reason", "Trend", "VariableView", "View"]
