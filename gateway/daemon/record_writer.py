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
* The record vanishing from its path is noticed (before every write, and every
  :data:`CHECK_S` while nothing is written) and said once: deleted, replaced by
  a directory or by another file, or overwritten in place. Deleted: it is made
  again at once, with every row of the vanished file (still open here). Its path
  taken by something else: the entries go on into the vanished file, counted
  (``away``; ``QV_RecordDropped`` counts them: not in the record at its path) until the path
  is free, and the record is then made again there with all of them. Stopped
  before that, the rows held are saved beside it (``<record>.saved-<time>``),
  never thrown away.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import sqlite3
import stat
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
#: how often the writer looks at its record's path while nothing is written (seconds)
CHECK_S = 1.0
#: the first bytes of every SQLite database file
SQLITE_HEADER = b"SQLite format 3\x00"


@dataclass
class WriterStats:
    """Counters of the writer; read by the loop (status text, status frame)."""

    entries: int = 0  # entries taken by append()/log()
    written: int = 0  # entries written
    dropped: int = 0  # entries refused because the queue was full
    errors: int = 0  # entries lost to a write error other than a lock
    retries: int = 0  # writes retried because the database was locked or busy
    recreated: int = 0  # times the record was made again after it vanished from its path
    away: int = 0  # entries that came while the record was away from its path (kept)

    @property
    def missing(self) -> int:
        """Entries not in the record at its path when they came: ``QV_RecordDropped``."""
        return self.dropped + self.away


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
        self._opener = opener or (lambda: Record(self.path))
        self._identity: tuple[int, int] | None = None  # (device, inode) of the open record
        self._away: str | None = None  # what happened to the record, while it is away
        self._broken = False  # the open record's file was overwritten in place
        self._held: list[tuple[Any, ...]] = []  # rows of a vanished record not yet put back
        self._thread = threading.Thread(target=self._work, name="quadvote-record", daemon=True)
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
    def _work(self) -> None:
        rt.normal_scheduling()
        try:
            record: Record | None = self._opener()
        except RecordError as exc:
            self._open_error = exc
            self._opened.set()
            return
        self._identity = _identity(self.path)
        self._opened.set()
        try:
            while True:
                try:
                    item = self._queue.get(timeout=CHECK_S)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    return
                record = self._watch(record)
                if item is not None:
                    self._write(record, item)
        finally:
            self._last(record)

    # -- the record vanishing from its path -------------------------------------------------
    def _vanished(self) -> str | None:
        """What happened to the record at its path (None: it is there, as opened)."""
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return "was deleted"
        except OSError as exc:
            return f"cannot be looked at ({exc.strerror})"
        if stat.S_ISDIR(st.st_mode):
            return "was replaced by a directory"
        if (st.st_dev, st.st_ino) != self._identity:
            return "was replaced by another file"
        if self._broken or not _is_sqlite(self.path):
            self._broken = True
            return "was overwritten: it is no longer a SQLite database"
        return None

    def _free(self) -> bool:
        return not os.path.lexists(self.path) and self.path.parent.is_dir()

    def _watch(self, record: Record | None) -> Record | None:
        """Notice the record vanishing (said once), and make it again where it can."""
        if self._away is None:
            what = self._vanished()
            if what is None:
                return record
            self._away = what
            plan = (
                "making it again there with the rows the writer holds"
                if self._free()
                else "its entries are kept by the writer, and counted as not in the "
                "record, until the path is free again"
            )
            log.error("maintenance record %s %s while the gateway runs; %s", self.path, what, plan)
        if not self._free():
            return record
        return self._recreate(record)

    def _recreate(self, old: Record | None) -> Record | None:
        """The record made again at its free path, with every row the writer holds."""
        if old is not None:
            if not self._broken:
                with contextlib.suppress(RecordError):
                    self._held = self._held + old.rows()
            with contextlib.suppress(Exception):
                old.close()
        try:
            new = self._opener()
            new.insert(self._held)
        except RecordError as exc:
            log.error("maintenance record %s: cannot make it again: %s", self.path, exc)
            return None
        kept, self._held = len(self._held), []
        self._identity = _identity(self.path)
        what, self._away, self._broken = self._away, None, False
        self.stats.recreated += 1
        log.warning(
            "maintenance record %s made again (it %s) with the %d rows the writer held",
            self.path,
            what,
            kept,
        )
        return new

    def _last(self, record: Record | None) -> None:
        """Stopping: close the record; one that is away has its rows saved beside it."""
        if self._away is None or (record is None and not self._held):
            if record is not None:
                record.close()
            return
        rows = list(self._held)
        if record is not None:
            if not self._broken:
                with contextlib.suppress(RecordError):
                    rows = record.rows()
            with contextlib.suppress(Exception):
                record.close()
        if not rows:
            return
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
        saved = self.path.with_name(f"{self.path.name}.saved-{stamp}")
        try:
            with Record(saved) as spare:
                spare.insert(rows)
        except RecordError as exc:
            log.error(
                "maintenance record %s %s: %d rows lost, not even saved beside it: %s",
                self.path,
                self._away,
                len(rows),
                exc,
            )
            return
        log.error(
            "maintenance record %s %s: its %d rows are saved in %s",
            self.path,
            self._away,
            len(rows),
            saved,
        )

    def _write(self, record: Record | None, item: tuple[Any, ...]) -> None:
        if record is None or self._broken:  # nowhere to keep it: lost, counted
            self.stats.dropped += 1
            return
        if self._away is not None:
            self.stats.away += 1  # kept in the vanished record, not (yet) at its path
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
                "maintenance record %s: %d entries dropped (queue full, or no record to "
                "keep them in), %d lost to errors",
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


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _is_sqlite(path: Path) -> bool:
    """Does the file at ``path`` still begin as a SQLite database does? (Empty: it may be
    a new record whose pages are all in its WAL yet; unreadable: cannot tell. Neither is
    taken for overwritten.)"""
    try:
        with open(path, "rb") as f:
            head = f.read(len(SQLITE_HEADER))
    except OSError:
        return True
    return not head or head == SQLITE_HEADER
