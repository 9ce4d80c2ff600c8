"""The maintenance record written from a thread of its own, behind a bounded queue.

The real-time loop must never wait on the record: SQLite waits up to its busy
timeout (5 s) for a lock held by any reader or writer of the file, and a disk
can stall. So the loop only puts entries on a queue (:meth:`RecordWriter.append`,
:meth:`RecordWriter.log`: no I/O, never blocking) and this module's thread
writes them with :class:`gateway.files.record.Record`, which it opens and owns.

* A write refused because the database is locked or busy is retried until it
  succeeds: the entries wait in the queue, in order.
* A full queue drops the new entry and counts it (``dropped``); the loop shows
  the count in its status text, its stop summary and the status frame.
* Any other write error (disk full, file gone) is logged and counted
  (``errors``), and the writer goes on with the next entry.
* :meth:`RecordWriter.close` writes everything still queued before it returns,
  waiting up to its ``timeout`` for a lock to clear; what it could not write is
  said in one line, never dropped silently.
"""

from __future__ import annotations

import logging
import queue
import sqlite3
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gateway.daemon import rt
from gateway.errors import RecordError
from gateway.files.record import Record

log = logging.getLogger(__name__)

#: queued entries (a step's batch of fault events is one entry)
QUEUE_SIZE = 10_000
#: how long a write refused by a lock waits before it is tried again (seconds)
RETRY_S = 0.05
#: how long close() waits for the queue to be written (a lock to clear)
CLOSE_TIMEOUT_S = 30.0


@dataclass
class WriterStats:
    """Counters of the writer; read by the loop (status text, status frame)."""

    entries: int = 0  # entries taken by append()/log()
    written: int = 0  # entries written
    dropped: int = 0  # entries refused because the queue was full
    errors: int = 0  # entries lost to a write error other than a lock
    retries: int = 0  # writes retried because the database was locked or busy


_STOP = object()


def _is_lock(exc: RecordError) -> bool:
    """A write refused for a lock (another connection writes, or holds it)."""
    cause = exc.__cause__
    text = str(cause or exc).lower()
    return isinstance(cause, sqlite3.OperationalError) and ("locked" in text or "busy" in text)


class RecordWriter:
    """Opens the record at ``path`` in its own thread (``opener()``: a :class:`Record`,
    by default ``Record(path)``) and writes what it is given. SQLite connections
    belong to the thread that made them, hence the opener.

    The constructor waits until the record is open and raises its
    :class:`RecordError` (a bad path, a record held by another gateway: an error
    at start, not later).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        maxsize: int = QUEUE_SIZE,
        opener: Callable[[], Record] | None = None,
    ) -> None:
        self.path = Path(path)
        self.stats = WriterStats()
        self._queue: queue.Queue[Any] = queue.Queue(maxsize)
        self._opened = threading.Event()
        self._open_error: RecordError | None = None
        self._closing = False
        self._close_deadline = float("inf")
        self._abandoned = False  # close() timed out on a lock: the rest is counted, not tried
        self._thread = threading.Thread(
            target=self._work,
            args=(opener or (lambda: Record(self.path)),),
            name="quadvote-record",
            daemon=True,
        )
        self._thread.start()
        self._opened.wait()
        if self._open_error is not None:
            self._thread.join()
            raise self._open_error

    # -- the loop's side: never blocks, never does I/O --------------------------------
    def append(self, events: Sequence[Any]) -> bool:
        """Queue a step's fault events (:class:`~gateway.core.pipeline.FaultEvent`); False if
        the queue was full (the entry is dropped and counted)."""
        if not events:
            return True
        return self._put(("events", list(events)))

    def log(self, kind: str, detail: str = "", t: float | None = None) -> bool:
        """Queue a start/stop/reload/... entry, stamped now (``t``: the gateway's time)."""
        return self._put(("log", kind, detail, time.monotonic() if t is None else t))

    def _put(self, item: tuple[Any, ...]) -> bool:
        self.stats.entries += 1
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.stats.dropped += 1
            if self.stats.dropped == 1 or self.stats.dropped % 1000 == 0:
                log.warning(
                    "maintenance record %s: writer behind, queue full: %d entries dropped",
                    self.path,
                    self.stats.dropped,
                )
            return False
        return True

    @property
    def backlog(self) -> int:
        """Entries queued and not yet written."""
        return self._queue.qsize()

    # -- the writer thread ----------------------------------------------------------------
    def _work(self, opener: Callable[[], Record]) -> None:
        rt.normal_scheduling()
        try:
            record = opener()
        except RecordError as exc:
            self._open_error = exc
            self._opened.set()
            return
        self._opened.set()
        try:
            while True:
                item = self._queue.get()
                if item is _STOP:
                    return
                self._write(record, item)
        finally:
            record.close()

    def _write(self, record: Record, item: tuple[Any, ...]) -> None:
        if self._abandoned:
            self.stats.errors += 1
            return
        while True:
            try:
                if item[0] == "events":
                    record.append(item[1])  # each row's wall time from its event's t
                else:
                    record.log(item[1], item[2], t=item[3])
            except RecordError as exc:
                if _is_lock(exc):
                    if not (self._closing and time.monotonic() > self._close_deadline):
                        self.stats.retries += 1
                        if self.stats.retries == 1 or self.stats.retries % 100 == 0:
                            log.warning("maintenance record: %s; retrying", exc)
                        time.sleep(RETRY_S)
                        continue
                    self._abandoned = True
                self.stats.errors += 1
                log.error("maintenance record: %s (entry lost: %s)", exc, _describe(item))
                return
            self.stats.written += 1
            return

    # -- stop ---------------------------------------------------------------------------
    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Write everything queued, then close the record (waits up to ``timeout`` for
        a lock to clear; after that the entries still refused are counted as errors)."""
        if not self._thread.is_alive():
            return
        self._close_deadline = time.monotonic() + timeout
        self._closing = True
        self._queue.put(_STOP)  # blocks only while the queue is full: the writer drains it
        self._thread.join()
        if self.stats.errors or self.stats.dropped:
            log.error(
                "maintenance record %s: %d entries dropped (queue full), %d lost to errors",
                self.path,
                self.stats.dropped,
                self.stats.errors,
            )

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _describe(item: tuple[Any, ...]) -> str:
    if item[0] == "events":
        return f"{len(item[1])} fault events"
    return f"{item[1]} entry"
