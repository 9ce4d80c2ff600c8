"""The live loop: the stepping core on a real clock, with the bus, the sends and statistics.

When the gateway steps (the slot grid, frame mode, the deadline fallback, the
slots skipped after an overrun, the reload swap) is :mod:`gateway.core.stepper`'s
business. This shell adds what needs a real clock and real I/O:

* the wait on the bus up to the slot's deadline (a ``select``, or the virtual
  bus's blocking ``recv``: no polling sleep), each frame handed to the stepper
  with the time it was taken off the bus; deadlines are absolute
  (``next += period``, never ``sleep(period)``), so the grid never drifts;
* a frame is voted in the slot in which the kernel received it: after a late
  wake-up the frames stamped before the deadline are still taken for its slot
  (for at most a quarter period past it), the first stamped after it is held
  for the next one, so that a starved loop votes what a replay of a candump of
  the bus votes (counted in the bus counter ``taken_late``);
* overload: the wait hands frames on only until the deadline, so the step is
  on time whatever arrives; after a slot that stepped with frames still queued,
  the stale ones (older than a period) are dropped undecoded (within a quarter
  period), counted in the
  status frames (``frames_shed``, ``backlog_cycles``) and in the record (one
  ``overload`` / ``overload_end`` pair per episode);
* the sends: the outputs at once after a step (frame mode's latency is
  arrival -> send), then the status frame every ``status_divisor`` steps;
* statistics, nothing hidden: *lateness* is the wake-up at the deadline minus
  the deadline, a *late cycle* one later than ``late_threshold_s``, an
  *overrun* a slot whose work ends past the next deadline (the deadlines it
  passed are skipped and counted);
* the maintenance record and the log go through queues to threads of their
  own (:mod:`gateway.daemon.record_writer`, a ``QueueHandler``): this thread does no
  file, database or network I/O beyond the bus, and systemd's notify datagram,
  a non-blocking local send that must come from here (a stalled loop must stop
  pinging the watchdog);
* local Reset requests (``quadvote reset``) arrive from the socket's own thread
  through an inbox the stepping core empties at a step: this thread never
  touches that socket;
* control by flags, so that signal handlers and tests share one path:
  :meth:`Loop.request_stop` (SIGTERM, SIGINT: stop after the current slot) and
  :meth:`Loop.request_reload` (SIGHUP: the config is read, checked and built in
  a child process, :mod:`gateway.daemon.reload`, and handed over piece by piece
  in the time the slots leave after their steps, then swapped in after a step;
  a bad one, or one not built within its time bound, is logged in one line and
  the running one goes on);
* ``gc.freeze()`` after start-up and after a reload (``freeze_gc``): everything
  alive then is never scanned again, so a full collection cannot land in a
  slot (docs/benchmarks.md has the figures).
"""

from __future__ import annotations

import gc
import logging
import math
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from gateway.canbus.bus import GatewayBus
from gateway.canbus.busset import BusSet
from gateway.canbus.clock import MONOTONIC, Clock
from gateway.core.pipeline import Pipeline, StepResult
from gateway.core.reset import ResetInbox
from gateway.core.stepper import LoopSettings, Step, Stepper, StepStats
from gateway.daemon import rt
from gateway.daemon.builder import Gateway
from gateway.daemon.record_writer import RecordWriter
from gateway.daemon.reload import Handover, Job, Outcome, Reloader
from gateway.daemon.sdnotify import SdNotify

log = logging.getLogger(__name__)

#: the GIL switch interval while a reload's helper thread starts its child process
#: (Python code of multiprocessing's; the default is 5 ms)
RELOAD_SWITCH_INTERVAL_S = 0.0005

#: of each slot, at most this fraction goes to a reload's hand-over (frame mode's steps
#: on the next frames must not wait behind it for long)
HANDOVER_SHARE = 0.25
#: the time left in a slot a swap needs before the first one is measured
SWAP_RESERVE_S = 0.001

#: after a late wake-up, frames received before the deadline are still taken for its slot
#: for at most this fraction of a period past it (then: a backlog, shed after the step)
LATE_TAKE_SHARE = 0.25

#: how many per-cycle samples (lateness, latency, cpu) the statistics keep
SAMPLE_WINDOW = 1 << 17

#: how many late cycles and overruns :attr:`LoopStats.incidents` keeps (the newest)
INCIDENT_WINDOW = 1024

#: the rate check after the first second: warn when more deadlines than this were skipped
RATE_CHECK_S = 1.0
RATE_SKIPPED_FRACTION = 0.1


def _percentile(values: Sequence[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    k = min(len(ordered) - 1, max(0, math.ceil(q / 100.0 * len(ordered)) - 1))
    return ordered[k]


@dataclass(frozen=True)
class Incident:
    """A late cycle (woke at ``end``, after ``deadline``) or an overrun (work ended at
    ``end``, past the next ``deadline``), on the loop's clock, to line them up with
    other records of the machine (bench/gateway.py matches them with host steal time)."""

    kind: str  # "late" or "overrun"
    deadline: float
    end: float

    @property
    def excess_s(self) -> float:
        return self.end - self.deadline


@dataclass
class LoopStats(StepStats):
    """The stepping counters and the live ones, readable while the loop runs."""

    overruns: int = 0  # slots whose work ended past the next deadline
    late_cycles: int = 0  # wake-up later than the late threshold
    max_lateness_s: float = 0.0
    frames_in: int = 0
    frames_out: int = 0
    status_frames: int = 0
    events: int = 0
    reloads: int = 0
    reload_errors: int = 0
    lateness_s: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLE_WINDOW))
    latency_s: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLE_WINDOW))
    cpu_s: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLE_WINDOW))
    incidents: deque[Incident] = field(default_factory=lambda: deque(maxlen=INCIDENT_WINDOW))

    def summary(self) -> dict[str, float]:
        """p50/p99/max of lateness, latency and CPU per cycle, in seconds."""
        out: dict[str, float] = {}
        for name in ("lateness_s", "latency_s", "cpu_s"):
            values = list(getattr(self, name))
            base = name[:-2]
            out[f"{base}_p50"] = _percentile(values, 50)
            out[f"{base}_p99"] = _percentile(values, 99)
            out[f"{base}_max"] = max(values) if values else math.nan
        return out


class Loop:
    """The gateway's real-time loop; :meth:`run` in the main thread or any other."""

    @classmethod
    def of(cls, gateway: Gateway, bus: GatewayBus | BusSet, **kwargs: Any) -> Loop:
        """The loop that runs ``gateway`` (as :mod:`gateway.daemon.builder` built it) on
        ``bus``; keywords: the constructor's. The builder builds, the loop runs: the
        arrow goes from here to the builder, never back."""
        return cls(gateway.pipeline, bus, gateway.settings, **kwargs)

    def __init__(
        self,
        pipeline: Pipeline,
        bus: GatewayBus | BusSet,
        settings: LoopSettings,
        *,
        record: RecordWriter | None = None,
        notifier: SdNotify | None = None,
        reloader: Reloader | None = None,
        clock: Clock = MONOTONIC,
        after_slot: Callable[[Loop], None] | None = None,
        resets: ResetInbox | None = None,
    ) -> None:
        """``resets``: the local Reset requests (``quadvote reset``) the socket's thread
        (:mod:`gateway.daemon.reset_socket`) hands over; the stepping core decides them.

        ``bus``: one bus, or the :class:`BusSet` of a config's redundant buses (one wait
        on all, each frame sent where the config says, each bus lost and back on its own).
        """
        self.bus = bus if isinstance(bus, BusSet) else BusSet([bus])
        self.record = record
        self.notifier = notifier or SdNotify(env={})
        self.reloader = reloader
        self.clock = clock
        self.after_slot = after_slot  # a hook run at the end of every slot (tests, demo)
        self.stats = LoopStats()
        self.stepper = Stepper(pipeline, settings, stats=self.stats, resets=resets)
        self._stop = threading.Event()
        self._reload_requested = False
        self._reload_job: Job | None = None  # a child process at work
        self._handover: Handover | None = None  # its gateway coming over
        self._swaps_s: deque[float] = deque([SWAP_RESERVE_S], maxlen=5)  # recent swaps
        self._switch_interval = sys.getswitchinterval()
        self.running = threading.Event()  # set once the first slot has begun
        #: the slot grid's origin on the loop's clock: slot k ends at started_at + (k+1) * period
        self.started_at: float | None = None
        self._was_connected = True
        self._latency_mark = -math.inf  # the input frame the last latency sample ran from
        self._gc_enabled = True  # whether to turn the collector back on after a reload
        n = len(self.bus.buses)
        self._backlog_mark = [0] * n  # each bus's stats.backlog_slots seen so far
        self._overload_since: list[float | None] = [None] * n  # an overload under way: since
        self._overload_last = [0.0] * n  # its last cycle with a backlog
        self._overload_marks = [(0, 0)] * n  # backlog_slots, shed at its start
        self._frozen = False  # this loop called gc.freeze()
        self._rate_check_at = math.inf  # when the rate check looks at the first second
        self._rate_base = (0, 0, 0)  # (deadlines, skipped, steps) when the check began

    @property
    def pipeline(self) -> Pipeline:
        return self.stepper.pipeline

    @property
    def settings(self) -> LoopSettings:
        return self.stepper.settings

    @property
    def last_step(self) -> Step | None:
        return self.stepper.last

    @property
    def last_result(self) -> StepResult | None:
        step = self.stepper.last
        return None if step is None else step.result

    # -- control (signal handlers and tests) ----------------------------------------
    def request_stop(self) -> None:
        """Stop after the current slot (async-signal safe: sets a flag)."""
        self._stop.set()

    def request_reload(self) -> None:
        """Re-read the config after the current slot (async-signal safe: sets a flag)."""
        self._reload_requested = True

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    @property
    def reload_pending(self) -> bool:
        """A reload asked for, at work in the reload server, or coming over."""
        return (
            self._reload_requested or self._reload_job is not None or (self._handover is not None)
        )

    def install_signal_handlers(self) -> None:
        """SIGTERM/SIGINT -> request_stop, SIGHUP -> request_reload (main thread only)."""
        signal.signal(signal.SIGTERM, lambda *_: self.request_stop())
        signal.signal(signal.SIGINT, lambda *_: self.request_stop())
        signal.signal(signal.SIGHUP, lambda *_: self.request_reload())

    # -- the loop ---------------------------------------------------------------------
    def run(self, duration: float | None = None) -> LoopStats:
        """Run until stopped (or ``duration`` seconds of the clock); returns the statistics."""
        rt.set_timer_slack()
        self._freeze_gc(collect=True)
        now_of = self.clock.now
        stepper, stats, bus = self.stepper, self.stats, self.bus
        start = now_of()
        self.started_at = start
        stepper.start(start)
        bus.set_late_take(self.settings.period_s * LATE_TAKE_SHARE)
        # the grid on the wall clock, the clock of the frames' receive stamps (candump's):
        # which slot a captured frame was voted in is then a division, as the loop does it
        # (a division by the clock's speed: a virtual clock's real_seconds is its wait)
        speed = self.clock.speed
        wall = time.time() - (now_of() - start) / speed
        real_period = self.settings.period_s / speed
        log.info(
            "slot grid: slot 0 ends at %.6f on the wall clock, then one slot every %g s",
            wall + real_period,
            real_period,
        )
        end = math.inf if duration is None else start + duration
        newest = [-math.inf]  # arrival time of the newest frame fed

        def sink(msg: can.Message, t: float) -> None:
            stats.frames_in += 1
            newest[0] = t
            step = stepper.feed(msg, t)
            if step is not None:  # frame mode: this frame completed the cycle
                self._emit(step, t, stepper.deadline)

        next_status = start + self.settings.status_interval_s
        self._start_rate_check(start)
        self._record_log("start", self._describe(), start)
        self.notifier.watchdog(start)
        self.running.set()
        cpu_mark = time.thread_time()
        try:
            while not self._stop.is_set() and stepper.deadline <= end + 1e-9:
                deadline = stepper.deadline
                # -- wait for the deadline, feeding frames as they arrive -------------
                now = now_of()
                while now < deadline:
                    bus.wait(deadline, sink)
                    now = now_of()
                # a late wake-up: the frames received before the deadline are still this
                # slot's (as in a replay of the bus's candump); the first after it is held
                bus.take_late(deadline, sink)
                lateness = now - deadline
                stats.lateness_s.append(lateness)
                if lateness > stats.max_lateness_s:
                    stats.max_lateness_s = lateness
                if lateness > self.settings.late_s:
                    stats.late_cycles += 1
                    stats.incidents.append(Incident("late", deadline, now))
                step = stepper.close(now)
                if step is not None:
                    self._emit(step, newest[0], deadline + self.settings.period_s)
                # -- housekeeping: after the step, before the next slot ---------------
                self._housekeeping(now)
                for i, one in enumerate(bus.buses):  # a babbling bus is shed alone
                    if one.stats.backlog_slots != self._backlog_mark[i]:
                        self._backlog_mark[i] = one.stats.backlog_slots
                        # from the end of the step, in both modes: timer mode steps after
                        # ``now`` was taken, and a step longer than a quarter period left
                        # no time to shed, so the voter went on voting ever older frames
                        self._shed(i, now_of(), sink)
                    elif self._overload_since[i] is not None and now - self._overload_last[i] > 1:
                        self._overload_over(i, now)
                if now >= next_status:
                    next_status = now + self.settings.status_interval_s
                    self.notifier.status(self.status_text())
                if self.after_slot is not None:
                    self.after_slot(self)
                done = now_of()
                cpu_now = time.thread_time()
                stats.cpu_s.append(cpu_now - cpu_mark)
                cpu_mark = cpu_now
                following = stepper.deadline + self.settings.period_s
                missed = stepper.advance(min(done, end))  # deadlines after the end never fell due
                if missed:  # overrun: the deadlines passed are skipped, counted
                    stats.overruns += 1
                    stats.incidents.append(Incident("overrun", following, done))
                    log.debug(
                        "overrun in slot %d: work ended %.3f ms past the deadline, %d skipped",
                        stepper.slot - missed - 1,
                        (done - following) / self.clock.speed * 1e3,
                        missed,
                    )
                if done >= self._rate_check_at:
                    self._check_rate(done)
        finally:
            self.running.clear()
            self._end_reload()
            if self._frozen:
                gc.unfreeze()
                self._frozen = False
            for i, since in enumerate(self._overload_since):
                if since is not None:  # stopped in an overload: say how it went
                    self._overload_over(i, now_of())
            if bus.multi:
                for i in range(len(bus.buses)):
                    self._record_log("bus_health", self.bus_health_text(i, now_of()), now_of())
            self._record_log("stop", self.summary_text(), now_of())
        return stats

    def _shed(self, i: int, now: float, sink: Callable[[can.Message, float], None]) -> None:
        """The slot stepped with frames still queued: drop those that are stale.

        A frame that waited longer than a period is older than a newer sample of
        the same sensor behind it: dropped undecoded, within a quarter of a period
        after the step (``now``: when the step's work ended, in timer mode as in frame
        mode), so that the next slot starts on fresh frames and still has its time to
        decode them. Frames that merely arrived at the deadline are
        kept (the first one is fed, the rest wait for the next slot). Shedding
        starts an overload: one warning and one ``overload`` entry, then one
        ``overload_end`` with its counts once a second has passed without any.
        """
        bus = self.bus.buses[i]
        period = self.settings.period_s
        # a frame's age is on the wall clock (its receive timestamp): a period in real
        # seconds (the clock's speed, not its wait: a virtual clock's wait moves its time)
        shed = self.bus.shed(i, now + period / 4, period / self.clock.speed, sink)
        if not shed:
            return
        self._overload_last[i] = now
        if self._overload_since[i] is None:
            self._overload_since[i] = now
            self._overload_marks[i] = (bus.stats.backlog_slots - 1, bus.stats.shed - shed)
            text = (
                f"{bus.name}: more input than a cycle can decode; voting on time on the "
                "newest frames, shedding the stale ones"
            )
            log.warning("%s", text)
            self._record_log("overload", text, now)

    def _overload_over(self, i: int, now: float) -> None:
        since = self._overload_since[i]
        assert since is not None
        bus = self.bus.buses[i]
        b, marks = bus.stats, self._overload_marks[i]
        cycles, shed = b.backlog_slots - marks[0], b.shed - marks[1]
        lasted = (now - since) / self.clock.speed
        text = (
            f"{bus.name}: overload over after {lasted:.1f} s: "
            f"{cycles} cycles with a backlog, {shed} frames shed"
        )
        log.info("%s", text)
        self._record_log("overload_end", text, now)
        self._overload_since[i] = None

    def _emit(self, step: Step, newest_in: float, budget_end: float) -> None:
        """A step's sends and events: outputs first, then the status frame, the record."""
        bus, stats = self.bus, self.stats
        red = self.pipeline.redundancy
        plan = red.plan if red is not None and bus.multi else None
        for msg in step.result.frames:
            if bus.send(msg, budget_end, None if plan is None else plan.targets(msg)):
                stats.frames_out += 1
        if newest_in > self._latency_mark:  # newest input frame -> last output frame sent
            stats.latency_s.append(self.clock.now() - newest_in)
            self._latency_mark = newest_in
        if step.status_due:
            pages = bus.page_counts() if bus.multi else None
            for frame in self.stepper.status_frames(self.counters(), pages):
                if bus.send(frame, budget_end, None if plan is None else plan.targets(frame)):
                    stats.status_frames += 1
        events = step.result.events
        if events:
            stats.events += len(events)
            if self.record is not None:
                self.record.append(events)  # a queue: never waits

    def _freeze_gc(self, collect: bool) -> None:
        """``gc.freeze()`` if the settings ask for it (see the module docstring)."""
        if self.settings.freeze_gc:
            if collect:
                gc.collect()
            gc.freeze()
            self._frozen = True

    def _housekeeping(self, now: float) -> None:
        self.notifier.watchdog(now)
        self._watch_buses(now)
        if self._reload_requested and self._reload_job is None and self._handover is None:
            self._reload_requested = False  # a SIGHUP meanwhile: one more reload after it
            self._start_reload()
        job = self._reload_job
        if job is not None and job.done():
            self._reload_job = None
            sys.setswitchinterval(self._switch_interval)
            assert job.outcome is not None
            self._answered(job.outcome, now)
        if self._handover is not None:
            self._hand_over(now)

    def _watch_buses(self, now: float) -> None:
        """Each bus lost or back: reconnects per bus; one ``bus_lost`` / ``bus_restored``
        entry each, with the bus's name (and its counts, with several buses)."""
        bus, red = self.bus, self.pipeline.redundancy
        if not bus.multi:
            one = bus.primary
            if one.connected and self._was_connected:
                return
            changes = bus.watch(now, lambda i: self.pipeline.can_filters())
            for kind, _, _ in changes:
                self._was_connected = kind == "bus_restored"
                text = "interface lost, reconnecting" if kind == "bus_lost" else "reconnected"
                self._record_log(kind, f"{one.name}: {text}", now)
            return
        heard = [c.last_t for c in red.counts] if red is not None else None
        names = bus.names
        changes = bus.watch(
            now, lambda i: self.pipeline.can_filters(names[i]), heard, self.pipeline.silent_s
        )
        for kind, i, text in changes:
            others = [n for j, n in enumerate(names) if j != i and not bus.lost[j]]
            if kind == "bus_lost":
                text += f"; voting on {', '.join(others) or 'no bus'}"
                log.warning("%s", text)
            else:
                log.warning("%s", text)
            self._record_log(kind, text, now)
            self._record_log("bus_health", self.bus_health_text(i, now), now)

    def bus_health_text(self, i: int, now: float) -> str:
        """One bus's counts, for the record: frames, errors, outages, bus-off, silence."""
        bus = self.bus
        red = self.pipeline.redundancy
        b = bus.buses[i].stats
        text = f"{bus.names[i]}: {b.disconnects} disconnects, {b.recv_errors} receive errors"
        if red is not None:
            c = red.counts[i]
            silent = now - c.last_t
            text += (
                f", {c.frames} frames ({c.duplicates} duplicates, {c.refused} refused), "
                f"{c.error_frames} error frames, {c.bus_off} bus-off, "
                + (f"silent {silent:.3f} s" if math.isfinite(silent) else "never heard")
            )
        return text

    # -- the rate check -------------------------------------------------------------------
    def _start_rate_check(self, now: float) -> None:
        s = self.stats
        self._rate_base = (s.slots + s.missed_deadlines, s.missed_deadlines, s.steps)
        self._rate_check_at = now + RATE_CHECK_S

    def _check_rate(self, now: float) -> None:
        """Once, a second after start (or a reload): a rate the machine cannot hold."""
        self._rate_check_at = math.inf
        s = self.stats
        deadlines0, skipped0, steps0 = self._rate_base
        deadlines = s.slots + s.missed_deadlines - deadlines0
        skipped = s.missed_deadlines - skipped0
        if deadlines <= 0 or skipped <= RATE_SKIPPED_FRACTION * deadlines:
            return
        rate = self.settings.rate_hz
        held = (s.steps - steps0) / RATE_CHECK_S
        speed = self.clock.speed
        at = "" if speed == 1.0 else f" at {speed:g}x real time"
        text = (
            f"rate_hz {rate:g}{at} is more than this machine holds: in the first second "
            f"{skipped} of {deadlines} deadlines were skipped, about {held:.0f} steps a second"
        )
        log.warning("%s", text)
        self._record_log("warning", text, now)

    # -- reload -------------------------------------------------------------------------
    def _start_reload(self) -> None:
        if self.reloader is None:
            log.warning("reload requested, but this loop has no config file to reload")
            return
        self.notifier.reloading()
        # the reloader's thread runs a little Python to ask the server and read its
        # answer: hand the interpreter back to the loop often meanwhile
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch_interval, RELOAD_SWITCH_INTERVAL_S))
        self._reload_job = self.reloader.start()  # a queue: no wait, no I/O here

    def _answered(self, outcome: Outcome, now: float) -> None:
        """The child's answer: an error (or a time bound passed), or a gateway to take over."""
        if outcome.payload is None:
            self._reject(outcome.error or "reload failed", now, outcome.abandoned)
            return
        for line in outcome.warnings:
            log.warning("%s", line)
        # no collection while the pieces come over: one would scan them all in a slot; the
        # loop's own garbage is freed by reference counts, and the swap freezes the rest
        self._gc_enabled = gc.isenabled()
        gc.disable()
        self._handover = Handover(outcome, now)
        self._hand_over(now)

    def _reject(self, text: str, now: float, abandoned: bool = False) -> None:
        self.stats.reload_errors += 1
        if abandoned:
            log.warning("reload abandoned, keeping the running config: %s", text)
        else:
            log.error("reload rejected, keeping the running config: %s", text)
        self._record_log("reload_rejected", text, now)
        self.notifier.ready(self.status_text())

    def _hand_over(self, now: float) -> None:
        """Right after a step: the reload's pieces that fit in this slot, then the swap."""
        handover = self._handover
        assert handover is not None
        clock, settings = self.clock, self.settings
        slot_end = self.stepper.deadline + settings.period_s
        share = HANDOVER_SHARE * settings.period_s / clock.speed
        mark = time.perf_counter()

        def left() -> float:
            spent = time.perf_counter() - mark
            return min((slot_end - clock.now()) / clock.speed, share - spent)

        try:
            new = handover.advance(left, now)
        except Exception as exc:  # a piece that does not unpickle: said, the old one goes on
            self._handover = None
            self._restore_gc()
            text = f"the reloaded gateway did not come over: {type(exc).__name__}: {exc}"
            self._reject(text, now)
            return
        if new is None:
            return
        swap_s = sorted(self._swaps_s)[len(self._swaps_s) // 2]  # a preempted one aside
        if left() < 3 * swap_s and not handover.stalled(now):
            return  # the swap in the next slot
        self._handover = None
        mark = time.perf_counter()
        self._swap(new, handover, now)
        self._swaps_s.append(time.perf_counter() - mark)

    def _restore_gc(self) -> None:
        if self._gc_enabled:
            gc.enable()

    def _swap(self, new: Gateway, handover: Handover, now: float) -> None:
        """Swap in the new pipeline right after a step (loop thread)."""
        old_rate, old_bus = self.settings.rate_hz, self.pipeline.config.bus
        swapped = self.stepper.swap(new.pipeline, new.settings)
        self._freeze_gc(collect=False)  # the new pipeline joins the permanent generation
        self._restore_gc()
        for i, one in enumerate(self.bus.buses):
            one.set_filters(self.pipeline.can_filters(self.bus.names[i]))
        self.stats.reloads += 1
        if self.settings.rate_hz != old_rate:
            self._start_rate_check(now)
            self.bus.set_late_take(self.settings.period_s * LATE_TAKE_SHARE)
        if self.reloader is not None:
            self.reloader.bounds(new.config.reload.timeout_s, new.config.reload.memory_mb)
        if new.config.bus != old_bus:
            log.warning("reload: bus settings changed; they take effect at the next restart")
        names = self.pipeline.names
        detail = f"{new.source or 'config'}: {len(names)} variables, state kept for " + (
            "all" if not swapped.fresh else f"{len(swapped.kept)} (new: {', '.join(swapped.fresh)})"
        )
        log.info("reloaded %s", detail)
        if handover.forced:
            log.warning(
                "reload: the hand-over took %.1f ms on the loop's thread, more than the "
                "slots leave at %g Hz",
                handover.spent_s * 1e3,
                self.settings.rate_hz,
            )
        self._record_log("reload", detail, now)
        self.notifier.ready(self.status_text())

    def _end_reload(self) -> None:
        """Stopping: a child at work is killed, a hand-over dropped."""
        job, self._reload_job = self._reload_job, None
        if job is not None:
            job.cancel()
            sys.setswitchinterval(self._switch_interval)
            log.info("stopping: the reload under way was abandoned")
        if self._handover is not None:
            self._handover = None
            self._restore_gc()

    # -- reporting ------------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """Loop, bus and record counters for the status frame (names of config.STATUS_ROLES)."""
        b = self.bus.stats
        c = self.stepper.counters()
        error_frames = self.pipeline.stats.error_frames
        c.update(
            tx_errors=b.enobufs + b.send_timeouts + b.send_dropped,
            bus_errors=error_frames + b.recv_errors,  # error frames, not outages
            disconnects=b.disconnects,
            frames_shed=b.shed,
            backlog_cycles=b.backlog_slots,
        )
        c.update({f"bus_{k}": v for k, v in b.as_dict().items()})
        if self.record is not None:
            w = self.record.stats
            c.update(record_dropped=w.missing, record_errors=w.errors)
        return c

    def status_text(self) -> str:
        """One line for systemd's STATUS= and the log."""
        s = self.stats
        text = (
            f"{s.steps} cycles, {s.overruns} overruns, {s.missed_deadlines} skipped deadlines, "
            f"{s.late_cycles} late, max lateness {s.max_lateness_s * 1e3:.2f} ms"
        )
        if not self.bus.multi and not self.bus.connected:
            text += ", bus down"
        elif self.bus.multi and any(self.bus.lost):
            down = [n for n, lost in zip(self.bus.names, self.bus.lost, strict=True) if lost]
            text += f", bus {', '.join(down)} down"
        if self.record is not None and (self.record.stats.missing or self.record.stats.errors):
            w = self.record.stats
            text += f", record: {w.dropped} entries dropped, {w.errors} lost to errors"
            if w.away:
                text += f", {w.away} kept while it was away from its path"
        return text

    def summary_text(self, now: float | None = None) -> str:
        """The stop summary: the status line, the longest gap between two steps and the
        time each variable spent at quality below 4."""
        s = self.stats
        below = self.stepper.quality_below_4_s(now)
        low = [f"{name} {secs:.2f} s" for name, secs in below.items() if secs > 0]
        shown = ", ".join(low[:6]) + (f" and {len(low) - 6} more" if len(low) > 6 else "")
        late = self.bus.stats.taken_late
        taken = f", {late} frames received before a deadline taken after it" if late else ""
        return (
            f"{self.status_text()}{taken}, longest gap between steps "
            f"{s.longest_gap_s * 1e3:.1f} ms; quality below 4: {shown or 'never'}"
        )

    def _describe(self) -> str:
        return (
            f"{self.bus.name}, {self.settings.rate_hz:g} Hz, {self.settings.mode} mode, "
            f"{len(self.pipeline.names)} variables"
        )

    def _record_log(self, kind: str, detail: str, t: float) -> None:
        if self.record is not None:
            self.record.log(kind, detail, t)  # a queue: never waits
