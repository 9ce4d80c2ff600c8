"""The stepping core: when the gateway votes, given the time of every frame.

It has no clock and does no I/O. The live loop (:mod:`gateway.daemon.loop`), log
replay and the tests hand it timestamped frames and the passing of deadlines;
it decides when the pipeline steps, so the same frames at the same times give
the same steps on any machine, however loaded.

Time is cut into *slots* of one period from ``origin``: slot k ends at its
deadline ``origin + (k + 1) * period``. Every slot has exactly one voter step,
so the voter's cycle count, and with it every persistence and healing time,
follows the slot grid:

* **timer** mode: the step is taken at the deadline;
* **frame** mode: the step is taken as soon as a frame completes the cycle
  (:meth:`Pipeline.ready`: every sensor not timed out has a sample newer than
  the previous step); the deadline is the fallback when a sensor is late or
  silent.

At most one step per slot. Frames that arrive after a slot's step wait for the
next slot's frames or its deadline: stepping on them at the next slot's start
would lock the gateway into voting one period late. When the work of a slot
ends past later deadlines (an overrun, live), those slots are skipped, never
caught up in a burst, and counted.

:meth:`Stepper.swap` puts a reloaded pipeline in between two steps, with the
voter state, samples and fault history of every kept variable carried over.

A recorded log can pause for days (two recordings merged, a logger stopped). A pause
longer than every sensor timeout has nothing to vote, so a log replay does not walk it
slot by slot: :meth:`Stepper.cross` closes the slot of the last frame before it and
starts the grid again half a period before the next frame, as at the start of a log,
in constant time (the voter from power-on unless the state is carried). :class:`Gap`
says what was crossed. The live loop never crosses: its clock does not jump.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import can
import numpy as np

from gateway.core.pipeline import Pipeline, StepResult
from gateway.core.reset import LocalAnswer, LocalRequest, ResetInbox
from gateway.files.config import MODES
from gateway.voter import BankState, VoterBank


@dataclass(frozen=True)
class LoopSettings:
    """How the gateway steps and runs; everything but the rate has a default."""

    rate_hz: float
    mode: str = "timer"
    status_divisor: int = 1  # status/heartbeat frame every N steps; 0: never
    late_threshold_s: float | None = None  # live: a late wake-up; default a tenth of the period
    status_interval_s: float = 1.0  # live: STATUS= to systemd and the debug log
    freeze_gc: bool = False  # live: gc.freeze() at start and after a reload

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise ValueError(f"rate_hz must be a positive number (got {self.rate_hz!r})")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)} (got {self.mode!r})")
        if self.status_divisor < 0:
            raise ValueError(f"status_divisor must be >= 0 (got {self.status_divisor!r})")
        late = self.late_threshold_s
        if late is not None and not (0 < late < self.period_s):
            raise ValueError(f"late_threshold_s must be in (0, period) (got {late!r})")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def late_s(self) -> float:
        return self.period_s / 10 if self.late_threshold_s is None else self.late_threshold_s

    @classmethod
    def from_config(cls, config: Any, mode: str | None = None) -> LoopSettings:
        """From a :class:`gateway.files.config.GatewayConfig` (``mode`` overrides its mode)."""
        return cls(
            rate_hz=float(config.rate_hz),
            mode=mode or str(config.mode),
            status_divisor=int(config.status_every),
            late_threshold_s=config.late_threshold_s,
            freeze_gc=bool(config.realtime.freeze_gc),
        )


@dataclass
class StepStats:
    """What the stepping did; the live loop's statistics extend it.

    (``gateway.daemon.loop.LoopStats``)
    """

    slots: int = 0  # slots whose deadline passed (skipped ones are not counted here)
    steps: int = 0
    frame_steps: int = 0  # stepped on the frame that completed the cycle
    deadline_steps: int = 0  # stepped at the deadline (timer mode, or frame mode's fallback)
    missed_deadlines: int = 0  # slots skipped because the work of an earlier one overran
    longest_gap_s: float = 0.0  # the longest time between two consecutive steps

    def counters(self) -> dict[str, int]:
        """The integer counters, by field name (the status frame and the summaries)."""
        return {
            k: v for k, v in self.__dict__.items() if isinstance(v, int) and not isinstance(v, bool)
        }


class Step(NamedTuple):
    """One voter step: which slot, when, on what, and what the pipeline produced.

    (A named tuple: built on the path from the completing frame to the sends, where a
    frozen dataclass's construction costs four times as much.)
    """

    slot: int  # the slot's index on the grid, counting skipped slots
    t: float  # the time of the step (the frame's time, or the time the deadline was seen)
    on_frames: bool  # True: a frame completed the cycle; False: the deadline passed
    result: StepResult  # output, frames to send, fault events, resets
    status_due: bool  # the status frames are due after this step (Stepper.status_frames)


@dataclass(frozen=True)
class Gap:
    """A pause in the frames crossed by :meth:`Stepper.cross` (no step in it)."""

    start: float  # the time of the last frame before it
    length_s: float  # from that frame to the next
    slots: int  # the slots of the grid it spanned, never stepped
    carried: bool  # the voter state went on across it (else: power-on)


def max_gap_default(config: Any) -> float:
    """The longest pause a replay votes through slot by slot: 4 times the longest sensor
    timeout, and at least 1 s (a logger's short pause is voted as live would vote it)."""
    longest = max((s.timeout_s for v in config.variables for s in v.sensors), default=0.0)
    return max(1.0, 4.0 * float(longest))


@dataclass(frozen=True)
class Swapped:
    """What :meth:`Stepper.swap` carried over."""

    kept: list[str]  # variables whose voter state and samples continue
    fresh: list[str]  # new variables, starting from the power-on state


class Stepper:
    """Steps a :class:`Pipeline` on a slot grid, from the times it is given."""

    def __init__(
        self,
        pipeline: Pipeline,
        settings: LoopSettings,
        origin: float = 0.0,
        *,
        stats: StepStats | None = None,
        stage: Callable[[float], StepResult] | None = None,
        resets: ResetInbox | None = None,
    ) -> None:
        """``stage``: what a step runs at its time instead of ``pipeline.step`` (a
        parameter sweep feeds :meth:`Pipeline.inputs` to a bank of its own). Its
        results are not the pipeline's variables, so the stepper then keeps no time
        at quality below 4 (:meth:`quality_below_4_s` stays at 0).

        ``resets``: local Reset requests (``quadvote reset``), decided at the next step
        by :meth:`Pipeline.local_reset` right before the pipeline steps, so that an
        accepted one is applied in that step, and answered right after it."""
        self.pipeline = pipeline
        self.settings = settings
        self.stats = stats if stats is not None else StepStats()
        self._stage = stage
        self.resets = resets
        self.last: Step | None = None  # the newest step
        self._frame_mode = settings.mode == "frame"
        self._last_t: float | None = None
        self._below: dict[str, float] = {}  # seconds at quality below 4, closed intervals
        self._below_since: dict[str, float] = {}  # open intervals: variable -> since
        self._low_key = b""
        self._unseen: tuple[float, np.ndarray] | None = None  # a step's quality, not yet seen
        self._power_on: BankState | None = None  # the bank's power-on state (cross)
        self.start(origin)

    def start(self, origin: float) -> None:
        """Begin the slot grid at ``origin``: slot 0 ends at ``origin + period``."""
        self.origin = origin
        self.pipeline.expect_from(origin)
        self.slot = 0
        # the grid: slot k ends at _grid_t + (k - _grid_k + 1) * _period (a product, not a
        # running sum: slot 1000 of a 100 Hz grid ends at exactly 10.0 s after its origin)
        self._grid_t, self._grid_k, self._period = origin, 0, self.settings.period_s
        self.deadline = origin + self._period
        self.stepped = False  # the current slot has had its step

    # -- time passing ---------------------------------------------------------------
    def feed(self, msg: can.Message, t: float) -> Step | None:
        """One frame received at ``t``, in the current slot; in frame mode the frame that
        completes the cycle steps the pipeline, and the step is returned.

        :meth:`run` closes the slot first when ``t`` is at or past its deadline; the live
        loop hands over every frame it drained while waiting for the deadline, so there
        one taken off the bus just after it still counts for the slot."""
        pipeline = self.pipeline
        pipeline.feed(msg, t)
        if self._frame_mode and not self.stepped and pipeline.ready(t):
            return self._step(t, True)
        return None

    def close(self, t: float) -> Step | None:
        """The current slot's deadline has passed, seen at ``t``: its step if it had none."""
        if self.stepped:
            return None
        return self._step(t, False)

    def advance(self, done: float | None = None) -> int:
        """Move to the next slot. ``done``: when the closed slot's work ended; the slots
        whose deadline had passed by then are skipped. Returns how many were skipped."""
        self.stats.slots += 1
        self._see_quality()
        if self.settings.period_s != self._period:  # a swap changed the rate: rebase the grid
            self._grid_t, self._grid_k = self.deadline, self.slot + 1
            self._period = self.settings.period_s
        self.slot += 1
        self.stepped = False
        self.deadline = self._deadline_of(self.slot)
        if done is None or done < self.deadline:
            return 0
        missed = math.floor((done - self.deadline) / self._period) + 1
        self.slot += missed
        self.deadline = self._deadline_of(self.slot)
        self.stats.missed_deadlines += missed
        return missed

    def _deadline_of(self, slot: int) -> float:
        return self._grid_t + (slot - self._grid_k + 1) * self._period

    def advance_to(self, t: float) -> Iterator[Step]:
        """Close every slot whose deadline is at or before ``t``, stepping at the deadline
        itself (virtual time: the work takes no time, nothing is skipped)."""
        while self.deadline <= t:
            deadline = self.deadline
            step = self.close(deadline)
            self.advance(deadline)
            if step is not None:
                yield step

    def cross(self, last: float, t: float, *, carry: bool = False) -> tuple[list[Step], Gap]:
        """A pause in the frames from ``last`` (the newest frame's time) to ``t`` (the next
        one's), longer than every sensor timeout: close the slot of the frame at ``last``,
        then start the grid again half a period before ``t``, in constant time whatever
        the length. Slots keep their numbering (the slot after the pause is numbered as
        if the grid had run through it, to within one), so a slot's index still tells
        its time. The voter starts from power-on unless ``carry``; the samples are all
        older than their timeouts by then either way.

        Returns the steps of the closed slot and the :class:`Gap`."""
        if t < last:
            raise ValueError(f"a gap ends before it starts ({t!r} < {last!r})")
        steps = list(self.advance_to(self.deadline)) if self.deadline > last else []
        period = self._period
        origin = t - period / 2
        start = self.deadline - period  # the open slot's start, after the frame at ``last``
        spanned = max(0, round((origin - start) / period))
        self._see_quality()
        now = self._last_t if self._last_t is not None else last
        for name, since in self._below_since.items():  # no time at quality below 4 in a gap
            self._below[name] = self._below.get(name, 0.0) + max(0.0, now - since)
        self._below_since.clear()
        self._low_key = b""
        self.slot += spanned
        self._grid_t, self._grid_k = origin, self.slot
        self.deadline = self._deadline_of(self.slot)
        self.stepped = False
        self.pipeline.expect_from(origin)
        if not carry:
            bank = self.pipeline.bank
            if self._power_on is None:
                self._power_on = VoterBank(bank.params).state
            bank.state = self._power_on
        return steps, Gap(last, t - last, spanned, carry)

    def run(
        self,
        frames: Iterable[tuple[can.Message, float]],
        until: float | None = None,
        *,
        max_gap: float = math.inf,
        carry: bool = False,
        on_gap: Callable[[Gap], None] | None = None,
    ) -> Iterator[Step]:
        """Steps for ``(frame, t)`` pairs in time order, in their own time (a log's, a
        test's): no wall clock, so the same input always gives the same steps. With
        ``until``, the slots up to that time are closed after the last frame.

        ``max_gap``: a pause between two frames longer than this is crossed
        (:meth:`cross`, ``carry`` the voter state or not) and handed to ``on_gap``."""
        last: float | None = None
        for msg, t in frames:
            if last is not None and t - last > max_gap:
                steps, gap = self.cross(last, t, carry=carry)
                yield from steps
                if on_gap is not None:
                    on_gap(gap)
            elif t >= self.deadline:
                yield from self.advance_to(t)
            last = t
            step = self.feed(msg, t)
            if step is not None:
                yield step
        if until is not None:
            yield from self.advance_to(until)

    # -- the step ---------------------------------------------------------------------
    def _step(self, t: float, on_frames: bool) -> Step:
        stage = self._stage
        inbox = self.resets
        asked = self._local_resets(inbox, t) if inbox is not None and inbox.pending else None
        result = self.pipeline.step(t) if stage is None else stage(t)
        if asked:
            for request, answer in asked:
                request.reply(answer)
        st = self.stats
        st.steps += 1
        if on_frames:
            st.frame_steps += 1
        else:
            st.deadline_steps += 1
        self.stepped = True
        if self._last_t is not None and t - self._last_t > st.longest_gap_s:
            st.longest_gap_s = t - self._last_t
        self._last_t = t
        if stage is None:
            self._see_quality()
            self._unseen = (t, result.output.quality)  # looked at after the sends (advance)
        divisor = self.settings.status_divisor
        step = Step(self.slot, t, on_frames, result, divisor > 0 and st.steps % divisor == 0)
        self.last = step
        return step

    def _local_resets(self, inbox: ResetInbox, t: float) -> list[tuple[LocalRequest, LocalAnswer]]:
        """The local requests waiting, decided at ``t`` (answered after the step)."""
        pipeline = self.pipeline
        return [
            (r, pipeline.local_reset(r.variables, r.peer.source, t, r.peer.quiet_as))
            for r in inbox.take(t)
            if r.claim()
        ]

    def _see_quality(self) -> None:
        """Open and close the intervals at quality below 4 (only on a change: cheap)."""
        if self._unseen is None:
            return
        t, quality = self._unseen
        self._unseen = None
        low = quality < 4
        key = low.tobytes()
        if key == self._low_key:
            return
        self._low_key = key
        for v, name in enumerate(self.pipeline.names):
            since = self._below_since.get(name)
            if low[v] and since is None:
                self._below_since[name] = t
            elif not low[v] and since is not None:
                del self._below_since[name]
                self._below[name] = self._below.get(name, 0.0) + t - since

    def quality_below_4_s(self, now: float | None = None) -> dict[str, float]:
        """Seconds each variable spent at quality below 4 (up to ``now``, default the
        newest step), for every variable voted so far."""
        self._see_quality()
        if now is None:
            now = self._last_t if self._last_t is not None else self.origin
        out = {name: 0.0 for name in self.pipeline.names}
        out.update(self._below)
        for name, since in self._below_since.items():
            out[name] = out.get(name, 0.0) + max(0.0, now - since)
        return out

    # -- status -------------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """The stepping counters for the status frame (roles of config.STATUS_ROLES)."""
        c = self.stats.counters()
        c.update(cycles=self.stats.steps, mode=MODES.index(self.settings.mode))
        return c

    def status_frame(self, counters: Mapping[str, int] | None = None) -> can.Message | None:
        """The status frame after a step (None if the config has none); ``counters``
        default to :meth:`counters` (the live loop adds its own and the bus's)."""
        return self.pipeline.status_frame(self.counters() if counters is None else counters)

    def status_frames(
        self,
        counters: Mapping[str, int] | None = None,
        buses: Sequence[Mapping[str, int]] | None = None,
    ) -> list[can.Message]:
        """What is due with the status after a step: the status frame, the health frame and
        the next pages of the E2E status frame and of the bus status frame, those the
        config has. ``buses``: the live loop's counts per bus (disconnects, up ...)."""
        c = self.counters() if counters is None else counters
        pipeline = self.pipeline
        frames = pipeline.status_frames(c)
        page = pipeline.e2e_status_frame()
        if page is not None:
            frames.append(page)
        t = self._last_t if self._last_t is not None else self.origin
        bus_page = pipeline.bus_status_frame(t, buses)
        if bus_page is not None:
            frames.append(bus_page)
        return frames

    # -- reload -------------------------------------------------------------------------
    def swap(self, pipeline: Pipeline, settings: LoopSettings) -> Swapped:
        """Continue with ``pipeline`` and ``settings`` from now on (call it between steps).

        The voter state of every variable kept by name, and its samples, pending Reset
        and fault history (:meth:`Pipeline.take_over`) carry over; a new rate takes
        effect from the next slot.
        """
        old = self.pipeline
        self._see_quality()  # by the old pipeline's names
        kept = carry_state(old.bank, old.names, pipeline.bank, pipeline.names)
        pipeline.take_over(old)
        now = self._last_t if self._last_t is not None else self.origin
        pipeline.expect_from(now)  # the sensors of a new variable, never heard yet
        for name in [n for n in self._below_since if n not in pipeline.names]:
            self._below[name] = self._below.get(name, 0.0) + now - self._below_since.pop(name)
        low = np.array([name in self._below_since for name in pipeline.names], dtype=bool)
        self._low_key = low.tobytes()
        self.pipeline, self.settings = pipeline, settings
        self._power_on = None
        self._frame_mode = settings.mode == "frame"
        return Swapped(kept, [n for n in pipeline.names if n not in kept])


def carry_state(
    old_bank: VoterBank, old_names: Sequence[str], new_bank: VoterBank, new_names: Sequence[str]
) -> list[str]:
    """Put ``old_bank``'s voter state into ``new_bank``; returns the names carried over.

    Same variables in the same order: the whole state. Otherwise per variable:
    a variable kept by name keeps its lane's state, a new one starts fresh.
    """
    if list(old_names) == list(new_names):
        new_bank.state = old_bank.state
        return list(new_names)
    old_state, fresh = old_bank.state, new_bank.state
    index = {name: i for i, name in enumerate(old_names)}
    parts = []
    kept = []
    for j, name in enumerate(new_names):
        if name in index:
            parts.append(old_state.take([index[name]]))
            kept.append(name)
        else:
            parts.append(fresh.take([j]))
    new_bank.state = BankState.join(parts)
    return kept
