"""What the demo saw, cycle by cycle, and whether the live run kept real time.

A :class:`Timeline` records every step the stepping core takes: the inputs the
step voted (:attr:`Pipeline.last_inputs`), a copy of the voter's outputs, the
fault events, and, for each persistent miscompare declared, the voter's state
that explains it (its own filter, or the two-valid rule of §2.3.2). The live
loop records into it from its ``after_slot`` hook; :func:`run_virtual` from the
stepping core on the simulator's own frame times. The view and the summary
read nothing else.

Keeping real time is checked, not assumed: :func:`expected_inputs` feeds the same
frames to a fresh pipeline at their scheduled times (no voter step, so it is
cheap) and gives the inputs each slot votes on a virtual clock. A live cycle
whose inputs are those is the virtual run's cycle (the voter is deterministic:
the same inputs in the same order give the same outputs); a slot skipped, or
voted on late or stale frames, is a cycle the machine did not keep.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import can
import numpy as np

from gateway.core.pipeline import FaultEvent, Pipeline
from gateway.core.stepper import Gap, Step, max_gap_default
from gateway.daemon.builder import Gateway
from gateway.voter import VoterOutput


@dataclass(frozen=True)
class Cause:
    """Why a persistent miscompare fault was declared: the voter's state at that step.

    ``own``: the signal's own filter passed the ON threshold. ``partner``: the signal
    (1..4) whose fault failed this one by the two-valid rule (§2.3.2: of two valid
    signals neither can be shown right), None if the rule did not act.
    """

    signal: int
    own: bool
    partner: int | None
    filt: float  # the signal's own filter output at that step
    partner_filt: float | None
    on: float  # the ON threshold


@dataclass(frozen=True)
class Cycle:
    """One step: its slot, the inputs it voted, what the voter said."""

    slot: int
    t: float  # the slot's start in scenario time (slot x period)
    values: np.ndarray  # (V, 4) the sensor values voted
    valid_in: np.ndarray  # (V, 4) their input validity (0: validity bit 0, or timed out)
    bit: np.ndarray  # (V, 4) the validity bit the newest frame carried
    out: VoterOutput  # the voter's outputs (views of the timeline's arrays)
    events: tuple[FaultEvent, ...]
    causes: tuple[tuple[int, Cause], ...]  # (variable, cause) per miscompare declared


#: the VoterOutput fields, in order
_FIELDS = tuple(f.name for f in fields(VoterOutput))


class Timeline:
    """Every step of a run, by slot: arrays filled in place (the loop's thread writes, no
    object per cycle for the garbage collector to scan), read by the view and the summary."""

    def __init__(self, gw: Gateway, slots: int) -> None:
        self.gw = gw
        self.config = gw.config
        self.names = tuple(v.name for v in gw.config.variables)
        self.period = gw.settings.period_s
        self.slots = slots  # how many slots the run has
        n = len(self.names)
        self.stepped = np.zeros(slots, dtype=bool)
        self.values = np.full((slots, n, 4), np.nan)
        self.valid_in = np.zeros((slots, n, 4), dtype=bool)
        self.bit = np.zeros((slots, n, 4), dtype=bool)
        self._out: dict[str, np.ndarray] = {}
        self.events: dict[int, tuple[FaultEvent, ...]] = {}
        self.causes: dict[int, tuple[tuple[int, Cause], ...]] = {}
        self.count = 0  # steps recorded
        self.newest = -1  # the slot of the newest step
        self._causes: dict[tuple[int, int], Cause] = {}
        self._cleared: dict[tuple[int, int], float] = {}  # lane -> when its last fault cleared
        self.last_event: tuple[float, FaultEvent] | None = None
        self.gaps: list[Gap] = []  # pauses of the frames crossed (run_virtual)
        self.in_gap = np.zeros(slots, dtype=bool)  # the slots a gap spanned: never stepped

    def gap(self, gap: Gap, next_slot: int) -> None:
        """A gap crossed; ``next_slot``: the slot after it."""
        self.gaps.append(gap)
        self.in_gap[max(0, next_slot - gap.slots) : max(0, min(next_slot, self.slots))] = True

    def _store(self, k: int, out: VoterOutput) -> None:
        if not self._out:  # shapes and dtypes from the first output
            for name in _FIELDS:
                a = np.asarray(getattr(out, name))
                self._out[name] = np.zeros((self.slots, *a.shape), dtype=a.dtype)
        for name in _FIELDS:
            self._out[name][k] = getattr(out, name)

    def record(self, step: Step, pipeline: Pipeline) -> None:
        """The step just taken (call it before the next one: it reads the pipeline)."""
        k = step.slot
        if not 0 <= k < self.slots:
            return
        inputs = pipeline.last_inputs
        assert inputs is not None, "record() after a step"
        self.values[k], self.valid_in[k] = inputs.values, inputs.valid
        self.bit[k] = pipeline.validity
        self._store(k, step.result.output)
        events = tuple(step.result.events)
        if events:
            t = k * self.period
            causes = self._explain(events, pipeline)
            for e in events:
                if e.signal is None:
                    continue
                lane = (self.names.index(e.variable), e.signal - 1)
                if e.kind == "miscompare" and e.state == "cleared":
                    self._causes.pop(lane, None)
                if e.state == "cleared":
                    self._cleared[lane] = t
            for v, cause in causes:
                self._causes[(v, cause.signal - 1)] = cause
            self.events[k] = events
            self.causes[k] = tuple(causes)
            self.last_event = (t, events[-1])
        self.stepped[k] = True
        self.count += 1
        self.newest = k

    def cycle(self, k: int) -> Cycle | None:
        """Slot ``k`` as a :class:`Cycle` (None if it had no step)."""
        if not (0 <= k < self.slots and self.stepped[k]):
            return None
        out = VoterOutput(**{name: self._out[name][k] for name in _FIELDS})
        return Cycle(
            k,
            k * self.period,
            self.values[k],
            self.valid_in[k],
            self.bit[k],
            out,
            self.events.get(k, ()),
            self.causes.get(k, ()),
        )

    @property
    def latest(self) -> Cycle | None:
        return self.cycle(self.newest)

    @property
    def cycles(self) -> list[Cycle]:
        """Every recorded step, in slot order."""
        return [c for k in np.flatnonzero(self.stepped).tolist() if (c := self.cycle(k))]

    def output(self, name: str) -> np.ndarray:
        """One VoterOutput field over the slots stepped, (steps, ...)."""
        return self._out[name][self.stepped]

    def _explain(self, events: Sequence[FaultEvent], pipeline: Pipeline) -> list[tuple[int, Cause]]:
        declared = [e for e in events if e.kind == "miscompare" and e.state == "declared"]
        if not declared:
            return []
        state = pipeline.bank.state  # a snapshot: only at the few steps that declare one
        out = []
        for e in declared:
            assert e.signal is not None
            v, i = self.names.index(e.variable), e.signal - 1
            on = self.config.variables[v].params.miscompare.persistent_on
            own = bool(state.own[v, i])
            partner = int(state.partner[v, i]) if bool(state.pair[v, i]) else None
            out.append(
                (
                    v,
                    Cause(
                        e.signal,
                        own,
                        None if partner is None else partner + 1,
                        float(state.filt[v, i]),
                        None if partner is None else float(state.filt[v, partner]),
                        on,
                    ),
                )
            )
        return out

    def cause(self, variable: int, lane: int) -> Cause | None:
        """Why the lane's miscompare fault (if on) was declared."""
        return self._causes.get((variable, lane))

    def cleared_at(self, variable: int, lane: int) -> float | None:
        """When the lane's newest fault cleared (scenario time), None if none has."""
        return self._cleared.get((variable, lane))


def run_virtual(
    gw: Gateway,
    frames: Iterable[tuple[can.Message, float]],
    origin: float,
    slots: int,
    max_gap: float | None = None,
) -> Timeline:
    """The stepping core on the frames' own times (a virtual clock): exact on any machine.

    A pause of the frames longer than ``max_gap`` (default
    :func:`gateway.core.stepper.max_gap_default`) is crossed as a replay crosses it
    (:meth:`gateway.core.stepper.Stepper.cross`) and kept in :attr:`Timeline.gaps`."""
    stepper = gw.stepper(origin)
    timeline = Timeline(gw, slots)
    limit = max_gap_default(gw.config) if max_gap is None else max_gap

    def on_gap(gap: Gap) -> None:
        timeline.gap(gap, stepper.slot)

    until = origin + slots * gw.settings.period_s
    for step in stepper.run(frames, until=until, max_gap=limit, on_gap=on_gap):
        timeline.record(step, stepper.pipeline)
    return timeline


def expected_inputs(
    gw: Gateway, frames: Iterable[tuple[can.Message, float]], origin: float, slots: int
) -> tuple[np.ndarray, np.ndarray]:
    """(values, input validities), each (slots, V, 4): what slot k votes on a virtual clock.

    A fresh pipeline on the same config gets every frame at its scheduled time and, at
    each slot's deadline, takes the first half of a step (:meth:`Pipeline.inputs`: the
    samples, the timeouts, the cycle consumed) without the voter's half.
    """
    pipe = Pipeline(gw.config, gw.db)
    pipe.expect_from(origin)
    period = gw.settings.period_s
    n = len(gw.config.variables)
    values = np.full((slots, n, 4), np.nan)
    valid = np.zeros((slots, n, 4), dtype=bool)
    k = 0
    deadline = origin + period
    for msg, t in frames:
        while k < slots and t >= deadline:
            values[k], valid[k], _ = pipe.inputs(deadline)
            k += 1
            deadline = origin + (k + 1) * period
        pipe.feed(msg, t)
    while k < slots:
        values[k], valid[k], _ = pipe.inputs(deadline)
        k += 1
        deadline = origin + (k + 1) * period
    return values, valid


@dataclass(frozen=True)
class RealTime:
    """How a live run kept (or did not keep) real time; every count is of slots (cycles)."""

    speed: float
    slots: int
    skipped: list[int]  # slots with no step: their deadline passed while an earlier one overran
    overruns: int  # cycles whose work ended after the next deadline
    late: int  # wake-ups at a deadline later than the loop's late threshold
    stale: list[int]  # stepped slots whose inputs were not their own sensor frames
    timeouts: int  # lane-cycles voted invalid because a sensor's frame was too old
    timeout_s: float
    wall_s: float  # how long the live run took
    max_late_s: float = 0.0  # the loop's latest wake-up at a deadline, in real seconds
    #: the stale slots one of whose own sensor frames was sent after the slot's deadline
    #: (the sensors' player woke up late); the others' frames were on the bus in time and
    #: the loop took them after the deadline. Empty when the sends were not timed.
    sent_late: list[int] = field(default_factory=list)
    timed_sends: bool = False  # whether ``sent_late`` was measured
    half_period_s: float = math.nan  # a frame's margin before its deadline, real seconds
    max_send_late_s: float = 0.0  # the sensors' latest send after a frame's time, real seconds

    @property
    def off(self) -> int:
        """Cycles the machine did not keep: skipped, or voted on other frames."""
        return len(self.skipped) + len(self.stale)

    @property
    def kept(self) -> bool:
        return self.off == 0

    @property
    def first_off_slot(self) -> int | None:
        off = self.skipped + self.stale
        return min(off) if off else None


def check_real_time(
    timeline: Timeline,
    expected: tuple[np.ndarray, np.ndarray],
    *,
    speed: float,
    stats: Any,
    timeouts: int,
    wall_s: float,
    upto: int | None = None,
    send_margin: np.ndarray | None = None,
    send_late_s: float = 0.0,
) -> RealTime:
    """Compare each live cycle's inputs with what its slot votes on a virtual clock.

    ``upto``: the slots the run reached (an interrupted run), default all of them.
    ``send_margin``: per slot, the least time (real seconds) from the send of one of its
    sensor frames to its deadline (negative: sent after it), to tell a late sender from
    a late loop; ``send_late_s``: the sensors' latest send after a frame's time."""
    n = timeline.slots if upto is None else max(0, min(upto, timeline.slots))
    values, valid = expected[0][:n], expected[1][:n]
    stepped = timeline.stepped[:n]
    skipped = np.flatnonzero(~stepped & ~timeline.in_gap[:n]).tolist()
    live = timeline.values[:n]
    same_values = (live == values) | (np.isnan(live) & np.isnan(values))
    same = same_values.all(axis=(1, 2)) & (timeline.valid_in[:n] == valid).all(axis=(1, 2))
    stale = np.flatnonzero(stepped & ~same).tolist()
    sent_late: list[int] = []
    if send_margin is not None:
        margin = np.asarray(send_margin, dtype=float)[:n]
        sent_late = [k for k in stale if k < len(margin) and margin[k] < 0]
    timeout_s = min(
        (s.timeout_s for v in timeline.config.variables for s in v.sensors), default=math.nan
    )
    return RealTime(
        speed=speed,
        slots=n,
        skipped=skipped,
        overruns=int(stats.overruns),
        late=int(stats.late_cycles),
        stale=stale,
        timeouts=timeouts,
        timeout_s=timeout_s,
        wall_s=wall_s,
        max_late_s=float(getattr(stats, "max_lateness_s", 0.0)) / speed,
        sent_late=sent_late,
        timed_sends=send_margin is not None,
        half_period_s=timeline.period / 2 / speed,
        max_send_late_s=send_late_s,
    )
