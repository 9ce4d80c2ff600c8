"""Several redundant buses as the loop needs them: one wait on all, fair draining, sends
where each frame goes, and the loss and return of each bus.

**One wait.** The loop waits on every bus at once with one ``select`` over their file
descriptors up to the slot's deadline: no polling sleep, no thread per socket. A bus
with no file descriptor (python-can's ``virtual`` interface: the tests, the demo)
gets one: :class:`ThreadedFd` reads it in a thread of its own (python-can's
Notifier does the same, one thread per bus) and signals an ``eventfd`` that the
``select`` watches. With one bus nothing changes: its own wait is the wait.

**Fair draining.** The buses that are readable are drained in turns of
:data:`TURN` frames each until all are empty or the deadline has come, so a bus that
floods cannot starve the others: each gets its turn in every round, and the
flooding bus's backlog is its own (counted, and shed on that bus alone by the loop).

**Which bus.** Every frame taken off bus *i* gets ``msg.channel`` set to that bus's
name before it is handed on: :class:`gateway.core.redundancy.Redundancy` accepts
and dedupes by it, exactly as in replay, where a log's channels are mapped to the
same names.

**Loss.** Each bus keeps :class:`gateway.canbus.bus.GatewayBus`'s rules (an outage
per interface loss, reconnects within its ``resume_s``); :meth:`BusSet.watch` says
when a bus is lost (its interface went away, or it fell silent after being heard
while the others carry on) and when it is back, once each.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import can

from gateway.canbus.bus import BusStats, GatewayBus, Sink

#: frames taken off one bus before the next readable bus gets its turn
TURN = 32
#: frames a reader thread holds for the loop at most (beyond: the oldest are dropped)
THREAD_QUEUE = 1 << 16
#: how long a reader thread blocks in one ``recv`` (it wakes at once on a frame)
THREAD_RECV_S = 0.5


def _in_turns(first: list[int], take: Callable[[int, int], int]) -> int:
    """Fair draining: ``take(i, n)`` takes up to :data:`TURN` frames off bus ``i`` (``n``:
    the frames handed on so far), bus after bus, again for each bus that filled its turn,
    until none does; returns the frames handed on."""
    turn, n = first, 0
    while turn:
        after = []
        for i in turn:
            got = take(i, n)
            n += got
            if got == TURN:
                after.append(i)
        turn = after
    return n


class ThreadedFd(can.BusABC):
    """A bus without a file descriptor, read by a thread of its own, with an ``eventfd``
    that is readable while frames are queued (see the module docstring).

    Receive errors of the inner bus (a closed virtual bus) are raised by the next
    :meth:`recv` in the caller's thread, so that the loop's own rules see them.
    """

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self._queue: deque[can.Message] = deque(maxlen=THREAD_QUEUE)
        self._efd = os.eventfd(0, os.EFD_NONBLOCK | os.EFD_CLOEXEC)
        self._error: BaseException | None = None
        self.received = 0  # frames the thread has taken off the inner bus
        self._stop = False
        self._lock = threading.Lock()
        self._done = self._closed = False
        super().__init__(channel=str(inner.channel_info))
        self.channel_info = f"{inner.channel_info} (read by a thread)"
        self._thread = threading.Thread(target=self._read, name="quadvote-bus-reader", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        inner, queue, efd = self.inner, self._queue, self._efd
        try:
            while not self._stop:
                try:
                    msg = inner.recv(THREAD_RECV_S)
                except Exception as exc:  # the loop's thread decides what it means
                    self._error = exc
                    os.eventfd_write(efd, 1)
                    return
                if msg is not None:
                    queue.append(msg)
                    self.received += 1
                    os.eventfd_write(efd, 1)
        finally:
            with self._lock:
                self._done = True
                if self._closed:
                    os.close(efd)

    def fileno(self) -> int:
        return self._efd

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        queue = self._queue
        if queue:
            return queue.popleft(), True
        with contextlib.suppress(BlockingIOError):  # empty: reset the eventfd, then look
            os.eventfd_read(self._efd)  # again (a frame may have come meanwhile)
        if queue:
            return queue.popleft(), True
        if self._error is not None:
            raise self._error
        if timeout is None or timeout > 0:
            select.select([self._efd], [], [], timeout)
            if queue:
                return queue.popleft(), True
        return None, True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def _apply_filters(self, filters: Any) -> None:
        if hasattr(self, "inner"):
            self.inner.set_filters(filters)

    def shutdown(self) -> None:
        """Stop the thread and close the inner bus; never waits for the thread."""
        self._stop = True
        try:
            self.inner.shutdown()
        finally:
            with self._lock:
                if not self._closed:
                    self._closed = True
                    if self._done:
                        os.close(self._efd)
            super().shutdown()


class BusSet:
    """The loop's buses: ``buses[i]`` is the config's ``names[i]``; one bus is today's path."""

    def __init__(self, buses: Sequence[GatewayBus], names: Sequence[str] | None = None) -> None:
        if not buses:
            raise ValueError("a bus set needs at least one bus")
        self.buses = list(buses)
        self.names = list(names) if names is not None else [b.name for b in self.buses]
        if len(self.names) != len(self.buses):
            raise ValueError("one name per bus")
        self.multi = len(self.buses) > 1
        self.clock = self.buses[0].clock
        self._real_seconds = self.buses[0]._real_seconds
        if self.multi:
            for b in self.buses:
                b.adopt(ThreadedFd)  # a bus without a file descriptor gets one
        self._sink: Sink | None = None
        self._tagged: list[Sink] = []
        self.lost = [False] * len(self.buses)  # as :meth:`watch` last reported it
        self.silent = [False] * len(self.buses)

    # -- the GatewayBus face of one bus (single-bus callers, the stop summary) ---------
    @property
    def primary(self) -> GatewayBus:
        return self.buses[0]

    @property
    def name(self) -> str:
        return self.buses[0].name if not self.multi else ", ".join(self.describe())

    def describe(self) -> Iterator[str]:
        for name, b in zip(self.names, self.buses, strict=True):
            yield f"{name} ({b.name})"

    @property
    def connected(self) -> bool:
        """Every bus connected."""
        return all(b.connected for b in self.buses)

    @property
    def stats(self) -> BusStats:
        """The counters of every bus, summed (the heartbeat's and health frame's roles)."""
        if not self.multi:
            return self.buses[0].stats
        total = BusStats()
        for b in self.buses:
            for k, v in b.stats.as_dict().items():
                setattr(total, k, getattr(total, k) + v)
        return total

    def shutdown(self) -> None:
        for b in self.buses:
            b.shutdown()

    # -- receive ------------------------------------------------------------------
    def _tags(self, sink: Sink) -> list[Sink]:
        if sink is not self._sink:

            def tagged(name: str) -> Sink:
                def put(msg: can.Message, t: float) -> None:
                    msg.channel = name
                    sink(msg, t)

                return put

            self._sink, self._tagged = sink, [tagged(n) for n in self.names]
        return self._tagged

    def wait(self, deadline: float, sink: Sink) -> int:
        """Block until a frame on any bus or ``deadline``, then drain the buses in turns
        (see the module docstring); returns the number of frames handed on."""
        if not self.multi:
            return self.buses[0].wait(deadline, sink)
        tags = self._tags(sink)
        remaining = self._real_seconds(deadline - self.clock())
        fds: dict[int, int] = {}
        for i, b in enumerate(self.buses):
            fd = b.fileno
            if fd is not None:
                fds[fd] = i
        if not fds:
            if remaining > 0:
                time.sleep(remaining)
            return 0
        held = [fd for fd, i in fds.items() if self.buses[i].holding]
        try:  # a frame held back from the last slot is ready now: no wait for it
            ready, _, _ = select.select(list(fds), [], [], 0.0 if held else max(remaining, 0.0))
            ready = list(dict.fromkeys([*held, *ready]))
        except (OSError, ValueError):  # a descriptor closed under us: find which
            ready = [fd for fd in fds if not _fd_ok(fd)]
            for fd in ready:
                self.buses[fds[fd]].lose(OSError(9, "Bad file descriptor"), "select")
            return 0
        buses = self.buses
        return _in_turns(
            [fds[fd] for fd in ready],
            lambda i, n: buses[i].drain(tags[i], until=deadline, limit=TURN, busy=n > 0),
        )

    def take_late(self, deadline: float, sink: Sink) -> int:
        """Every bus's frames received before ``deadline`` and still queued after it
        (:meth:`GatewayBus.take_late`), in turns of :data:`TURN` as :meth:`wait` drains."""
        if not self.multi:
            return self.buses[0].take_late(deadline, sink)
        tags, buses = self._tags(sink), self.buses
        return _in_turns(
            list(range(len(buses))),
            lambda i, _n: buses[i].take_late(deadline, tags[i], limit=TURN),
        )

    def set_late_take(self, seconds: float) -> None:
        """How long past a deadline the buses may still take frames received before it."""
        for b in self.buses:
            b.late_take_s = seconds

    def shed(self, i: int, until: float, older_than_s: float, sink: Sink) -> int:
        """Drop bus ``i``'s stale queued frames (:meth:`GatewayBus.shed`), that bus alone."""
        put = self._tags(sink)[i] if self.multi else sink
        return self.buses[i].shed(until, older_than_s, put)

    # -- send ---------------------------------------------------------------------
    def send(
        self, msg: can.Message, budget_end: float, targets: Sequence[int] | None = None
    ) -> bool:
        """Send on every bus (or ``targets``); True when it went out on at least one."""
        if not self.multi:
            return self.buses[0].send(msg, budget_end)
        sent = False
        for i in range(len(self.buses)) if targets is None else targets:
            sent = self.buses[i].send(msg, budget_end) or sent
        return sent

    # -- loss and return -------------------------------------------------------------
    def watch(
        self,
        now: float,
        filters: Callable[[int], Any],
        heard: Sequence[float] | None = None,
        silent_s: float = math.inf,
    ) -> list[tuple[str, int, str]]:
        """Reconnect the buses in an outage; the changes since the last call, as
        ``(bus_lost | bus_restored, bus, text)``. ``heard[i]``: bus i's newest frame
        (on ``now``'s clock): a bus heard once and silent for longer than ``silent_s``
        is lost too, and back with its next frame."""
        out = []
        for i, b in enumerate(self.buses):
            name = self.names[i]
            if not b.connected and b.maybe_reconnect(now):
                b.set_filters(filters(i))
            silent = heard is not None and now - heard[i] > silent_s and heard[i] > -math.inf
            lost = not b.connected or silent
            if lost and not self.lost[i]:
                why = "interface lost, reconnecting" if not b.connected else (
                    f"silent for more than {silent_s:g} s")  # fmt: skip
                out.append(("bus_lost", i, f"{name}: {why}"))
            elif not lost and self.lost[i]:
                why = "frames again" if self.silent[i] else "reconnected"
                out.append(("bus_restored", i, f"{name}: {why}, voting on it again"))
            if lost != self.lost[i]:
                self.silent[i] = silent and b.connected
            self.lost[i] = lost
        return out

    def page_counts(self) -> list[dict[str, int]]:
        """What only the live buses know, per bus, for the bus status frame."""
        return [
            {
                "disconnects": b.stats.disconnects,
                "recv_errors": b.stats.recv_errors,
                **({"up": 0} if self.lost[i] else {}),
            }
            for i, b in enumerate(self.buses)
        ]


def _fd_ok(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return False
    return True
