"""Virtual time on which the loop's work costs what it costs: the clock of the tests that
show a slot is never lost to something else in the process (a reload).

Waits cost nothing: when the loop waits on the bus up to its deadline, the time
jumps to the deadline at once, or to the next scheduled sensor frame, which is then
sent onto the bus (as :class:`tests.test_live_equals_replay.PlayingClock` does). Work
costs the real time the loop's thread spent on it, running or waiting for the
interpreter lock, but not the time it waited for a CPU (its run-queue delay, from
``/proc/self/task/<tid>/schedstat``): so a machine loaded by others changes how long
a test takes, not what it sees, while another thread of the process holding the lock
shows as a slot's work running late, as it does on a real-time host.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import can

from gateway.canbus.clock import Clock


def _run_queue_s(tid: int) -> float:
    """Seconds thread ``tid`` has waited on a run queue since it started."""
    try:
        with open(f"/proc/self/task/{tid}/schedstat", encoding="ascii") as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, ValueError, IndexError):
        return 0.0


class WorkTime(Clock):
    """``now()``: virtual seconds; waits jump, the loop thread's work is charged."""

    def __init__(
        self,
        start: float,
        frames: Iterator[tuple[can.Message, float]] | None = None,
        sender: can.BusABC | None = None,
    ) -> None:
        super().__init__(1.0, zero=True)
        self.base = start  # the virtual time at the mark
        self._mark: tuple[float, float] | None = None  # (perf_counter, run-queue s)
        self._tid: int | None = None
        self._frames = frames
        self._sender = sender
        self._due: tuple[can.Message, float] | None = None
        self.charged_max_s = 0.0  # the longest stretch of work charged between two waits
        self.now = self._now  # type: ignore[method-assign]

    def _now(self) -> float:
        if self._mark is None or threading.get_native_id() != self._tid:
            return self.base
        real = time.perf_counter() - self._mark[0]
        queued = _run_queue_s(self._tid) - self._mark[1]
        return self.base + max(0.0, real - queued)

    def _next_frame(self) -> tuple[can.Message, float] | None:
        if self._due is None and self._frames is not None:
            self._due = next(self._frames, None)
        return self._due

    def real_seconds(self, span: float) -> float:
        """The loop waits ``span`` (to its deadline): jump, sending the frames due first."""
        now = self._now()
        self.charged_max_s = max(self.charged_max_s, now - self.base)
        end = now + max(span, 0.0)
        due = self._next_frame()
        if due is not None and due[1] < end:
            t = max(due[1], now)
            while due is not None and due[1] <= t:
                assert self._sender is not None
                self._sender.send(due[0])
                self._due = None
                due = self._next_frame()
            self.base = t
        else:
            self.base = end
        self._tid = threading.get_native_id()
        self._mark = (time.perf_counter(), _run_queue_s(self._tid))
        return 0.0
