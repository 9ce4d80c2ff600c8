"""Playing a log onto a live bus at its recorded pace (``quadvote play``), like canplayer.

Pacing is kept apart from reading, as python-can's ``MessageSync`` does: the reader
(:mod:`gateway.files.logs`) yields ``(msg, t)``; :class:`Pacer` turns log time into a
monotonic deadline and sleeps to it. Every deadline is computed from the origin
(``wall0 + (t - t0) / speed``), never as "the previous one plus a gap", so sleeping
late never accumulates into drift: a frame sent late is counted, and the next one is
still due at its own time.

Unlike canplayer, which exits when a send fails with ENETDOWN, the player goes on
through an interface that goes down and comes back: sends go through
:class:`gateway.canbus.bus.GatewayBus`, which drops the bus when the interface is gone and
reopens it with backoff; frames due while it is down are dropped and counted (a
player that queued them would flood the bus on its return, which no real sensor
does).

Error frames in the log are not sent (a controller reports them, it cannot send
them); they are counted. Loops: each repetition starts one *loop gap* after the last
frame of the one before, the smallest interval between two frames of one id in the
log (for periodic traffic, its period), so a looped 40 s scenario stays on its grid.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import can

from gateway.canbus.bus import GatewayBus
from gateway.canbus.busset import BusSet

#: a frame later than this after its deadline counts as late (s)
LATE_S = 0.001
#: the longest single sleep while waiting for a frame's time: how soon a stop is seen (s)
WAKE_S = 0.1


@dataclass
class PlayStats:
    frames: int = 0  # frames taken from the log
    sent: int = 0
    dropped: int = 0  # not sent: the interface was down or the send failed in time
    error_frames: int = 0  # in the log, never sent
    late: int = 0  # sent more than LATE_S after their deadline
    max_late_s: float = 0.0
    loops: int = 0  # repetitions completed
    skipped_gap_s: float = 0.0  # log time skipped by max_gap

    def line(self) -> str:
        return (
            f"{self.sent} frames sent, {self.dropped} dropped, {self.error_frames} error frames "
            f"not sent, {self.late} late (max {self.max_late_s * 1e3:.2f} ms), "
            f"{self.loops} loops"
        )


class Pacer:
    """Monotonic deadlines for log times: ``wall0 + (t - t0) / speed``, drift-free.

    ``max_gap`` shortens pauses of the log longer than it (like canplayer ``-s``); the
    time skipped shifts every later deadline.
    """

    def __init__(
        self,
        speed: float = 1.0,
        *,
        max_gap: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a positive number (got {speed!r})")
        self.speed = speed
        self.max_gap = max_gap
        self.clock = clock
        self.sleep = sleep
        self.wall0: float | None = None
        self.t0 = 0.0
        self.skipped = 0.0
        self._last_t: float | None = None

    def deadline(self, t: float) -> float:
        """The monotonic time log time ``t`` is due (the first call fixes the origin)."""
        if self.wall0 is None:
            self.wall0 = self.clock()
            self.t0 = t
        elif self.max_gap is not None and self._last_t is not None:
            gap = t - self._last_t
            if gap > self.max_gap:
                self.skipped += gap - self.max_gap
        self._last_t = t
        return self.wall0 + (t - self.t0 - self.skipped) / self.speed

    def wait(self, t: float, stopped: Callable[[], bool] | None = None) -> float:
        """Sleep until log time ``t`` is due; returns how late the wake-up was (s, >= 0).

        The sleep is cut in slices of at most :data:`WAKE_S`, and ends early once
        ``stopped()`` is true: a pause of an hour in the log, or ``--speed 1e-9``, still
        stops within a slice of Ctrl-C or SIGTERM. The deadline stays the same, so
        slicing adds no drift."""
        due = self.deadline(t)
        now = self.clock()
        while due > now:
            if stopped is not None and stopped():
                return 0.0
            self.sleep(min(due - now, WAKE_S))
            now = self.clock()
        return max(0.0, now - due)


def loop_gap(frames: Iterable[tuple[can.Message, float]]) -> tuple[float, float, float]:
    """(first t, last t, smallest interval between two frames of one id) of a log."""
    last: dict[tuple[int, bool], float] = {}
    smallest = math.inf
    first = math.nan
    t = math.nan
    for msg, t in frames:
        if first != first:
            first = t
        key = (msg.arbitration_id, msg.is_extended_id)
        prev = last.get(key)
        if prev is not None and 0 < t - prev < smallest:
            smallest = t - prev
        last[key] = t
    return first, t, (smallest if math.isfinite(smallest) else 0.0)


def timeline(
    open_frames: Callable[[], Iterable[tuple[can.Message, float]]],
    loops: float = 1,
) -> Iterator[tuple[can.Message, float, int]]:
    """The log ``loops`` times (``math.inf``: forever) as one timeline: (msg, t, loop).

    ``open_frames`` opens the log anew for each repetition (streamed, never held).
    """
    offset = 0.0
    span: tuple[float, float, float] | None = None
    k = 0
    while k < loops:
        for msg, t in open_frames():
            yield msg, t + offset, k
        if span is None:
            span = loop_gap(open_frames())
        first, last, gap = span
        offset += last - first + gap
        k += 1


class Player:
    """Sends a timeline onto a :class:`GatewayBus` at its pace; survives the bus going away.

    Given a :class:`BusSet` of redundant buses, each frame goes onto the bus its
    ``channel`` names (a log read with the config's channel map, or the simulator's
    frames); a frame of no bus of the set is dropped and counted.
    """

    def __init__(
        self,
        bus: GatewayBus | BusSet,
        pacer: Pacer,
        *,
        on_sent: Callable[[can.Message, float], None] | None = None,
    ) -> None:
        self.buses = bus if isinstance(bus, BusSet) and bus.multi else None
        self.bus = bus.primary if isinstance(bus, BusSet) else bus
        self.pacer = pacer
        self.on_sent = on_sent
        self.stats = PlayStats()
        self._stop = False

    def request_stop(self) -> None:
        self._stop = True

    def _stopped(self) -> bool:
        return self._stop

    def play(self, frames: Iterable[tuple[can.Message, float, int]]) -> PlayStats:
        st = self.stats
        bus = self.bus
        buses = self.buses
        index = {} if buses is None else {n: i for i, n in enumerate(buses.names)}
        loop = 0
        for msg, t, k in frames:
            if self._stop:
                break
            if k != loop:
                st.loops += k - loop
                loop = k
            st.frames += 1
            if msg.is_error_frame:
                st.error_frames += 1
                continue
            late = self.pacer.wait(t, self._stopped)
            if self._stop:
                break
            if late > LATE_S:
                st.late += 1
                st.max_late_s = max(st.max_late_s, late)
            now = self.pacer.clock()
            if buses is not None:
                i = index.get(msg.channel)  # type: ignore[arg-type]
                if i is None:
                    st.dropped += 1
                    continue
                bus = buses.buses[i]
            if not bus.connected and not bus.maybe_reconnect(now):
                st.dropped += 1
                continue
            if bus.send(_for_sending(msg), now + 0.005):
                st.sent += 1
                if self.on_sent is not None:
                    self.on_sent(msg, t)
            else:
                st.dropped += 1
        else:
            st.loops += 1
        st.skipped_gap_s = self.pacer.skipped
        return st


def _for_sending(msg: can.Message) -> can.Message:
    """The frame as a bus sends it: no log channel, no receive flag."""
    if msg.channel is None and msg.is_rx:
        return msg
    out: Any = can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        dlc=msg.dlc,
        data=None if msg.is_remote_frame else bytes(msg.data),
        timestamp=msg.timestamp,
        check=False,
    )
    return out
