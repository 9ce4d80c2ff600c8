"""The maintenance record: every fault declared or cleared, every Reset, start, stop, reload.

The paper asks for the validities to be kept for maintenance after the flight.
One SQLite file in WAL mode: a batch of events is one transaction (``append``),
``synchronous=NORMAL`` keeps every committed batch across a process crash (WAL
may lose the last batches only on a power cut). The file is marked with
``PRAGMA application_id`` (``QVOT``) and versioned with ``PRAGMA user_version``
so ``quadvote faults`` can tell a quadvote record from any other database.

Each row has the wall-clock time in ISO 8601 UTC (fixed width, so text order is
time order) and the gateway's monotonic cycle time ``t`` (the event's step time;
for log entries the time of the call).
"""

from __future__ import annotations

import re
import sqlite3
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path

from gateway.errors import RecordError

APPLICATION_ID = 0x51564F54  # "QVOT"
SCHEMA_VERSION = 1
#: kinds written by :meth:`Record.log` (fault kinds come from gateway.pipeline)
LOG_KINDS = (
    "start",
    "stop",
    "reload",
    "reload_rejected",
    "reset",
    "bus_lost",
    "bus_restored",
    "error",
)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS events (
    id       INTEGER PRIMARY KEY,
    wall     TEXT    NOT NULL,  -- ISO 8601 UTC, e.g. 2024-05-01T12:00:00.123456Z
    t        REAL,              -- the gateway's monotonic cycle time, s
    variable TEXT,              -- NULL for start/stop/reload
    signal   INTEGER,           -- 1..4, NULL for per-variable kinds
    kind     TEXT    NOT NULL,
    state    TEXT    NOT NULL,
    detail   TEXT    NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS events_wall ON events (wall);
CREATE INDEX IF NOT EXISTS events_variable ON events (variable, wall);
"""


def utc_now() -> str:
    return iso_utc(datetime.now(timezone.utc))


def iso_utc(when: datetime) -> str:
    """Fixed-width ISO 8601 UTC with microseconds and a ``Z``."""
    return when.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


@dataclass(frozen=True)
class Row:
    id: int
    wall: str
    t: float | None
    variable: str | None
    signal: int | None
    kind: str
    state: str
    detail: str


def _check_marks(conn: sqlite3.Connection, path: Path, allow_new: bool) -> None:
    try:
        app = conn.execute("PRAGMA application_id").fetchone()[0]
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        tables = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        raise RecordError(f"{path}: not a quadvote record ({exc})") from exc
    if app == 0 and version == 0 and tables == 0 and allow_new:
        return
    if app != APPLICATION_ID:
        raise RecordError(f"{path}: not a quadvote record (SQLite application_id {app:#x})")
    if version > SCHEMA_VERSION:
        raise RecordError(
            f"{path}: record schema version {version} is newer than this quadvote's "
            f"({SCHEMA_VERSION})"
        )


class Record:
    """An open maintenance record, created if missing."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.conn = sqlite3.connect(str(self.path), isolation_level=None, timeout=5.0)
        except (OSError, sqlite3.Error) as exc:
            raise RecordError(f"{self.path}: cannot open the record: {exc}") from exc
        try:
            _check_marks(self.conn, self.path, allow_new=True)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=NORMAL")
            with self.conn:
                self.conn.execute("BEGIN")
                for stmt in filter(None, (s.strip() for s in _SCHEMA.split(";"))):
                    self.conn.execute(stmt)
                self.conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                self.conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        except RecordError:
            self.conn.close()
            raise
        except sqlite3.Error as exc:
            self.conn.close()
            raise RecordError(f"{self.path}: cannot use the record: {exc}") from exc

    def append(self, events: Sequence, wall: str | None = None) -> None:
        """Append a batch of :class:`~gateway.pipeline.FaultEvent` in one transaction."""
        if not events:
            return
        stamp = wall or utc_now()
        rows = [(stamp, e.t, e.variable, e.signal, e.kind, e.state, "") for e in events]
        self._write(rows)

    def log(
        self, kind: str, detail: str = "", t: float | None = None, variable: str | None = None
    ) -> None:
        """A start/stop/reload/reset/error entry (``detail``: free text, one line)."""
        if t is None:
            t = time.monotonic()
        self._write([(utc_now(), t, variable, None, kind, "", detail.replace("\n", " "))])

    def _write(self, rows: list[tuple]) -> None:
        try:
            with self.conn:
                self.conn.execute("BEGIN")
                self.conn.executemany(
                    "INSERT INTO events (wall, t, variable, signal, kind, state, detail) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?)",
                    rows,
                )
        except sqlite3.Error as exc:
            raise RecordError(f"{self.path}: cannot write the record: {exc}") from exc

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Record:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_RELATIVE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([smhd])\s*$")
_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400}


def parse_since(text: str, now: datetime | None = None) -> str:
    """``10m``, ``2h``, ``30s``, ``1d`` ago, or an ISO 8601 time (naive = UTC) -> ISO UTC."""
    now = now or datetime.now(timezone.utc)
    m = _RELATIVE.match(text)
    if m:
        return iso_utc(now - timedelta(seconds=float(m.group(1)) * _UNITS[m.group(2)]))
    try:
        when = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError:
        raise RecordError(
            f"--since: expected an ISO 8601 time or a duration like 10m, 2h, 1d (got {text!r})"
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return iso_utc(when)


def read_events(
    path: str | Path, since: str | None = None, variable: str | None = None
) -> list[Row]:
    """The record's rows, oldest first (``since``: ISO UTC as from :func:`parse_since`)."""
    p = Path(path)
    if not p.is_file():
        raise RecordError(f"{p}: no such record (is `record:` set in the config?)")
    try:
        conn = sqlite3.connect(f"file:{p}?mode=ro", uri=True, timeout=5.0)
    except sqlite3.Error as exc:
        raise RecordError(f"{p}: cannot open the record: {exc}") from exc
    try:
        _check_marks(conn, p, allow_new=False)
        sql = "SELECT id, wall, t, variable, signal, kind, state, detail FROM events"
        where, args = [], []
        if since is not None:
            where.append("wall >= ?")
            args.append(since)
        if variable is not None:
            where.append("variable = ?")
            args.append(variable)
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY id"
        return [Row(*r) for r in conn.execute(sql, args)]
    except sqlite3.Error as exc:
        raise RecordError(f"{p}: cannot read the record: {exc}") from exc
    finally:
        conn.close()


def format_table(rows: Iterable[Row]) -> list[str]:
    """Aligned text lines: a header, then one line per row."""
    head = ("TIME (UTC)", "T (s)", "VARIABLE", "SIGNAL", "KIND", "STATE", "DETAIL")
    body = [
        (
            r.wall,
            "" if r.t is None else f"{r.t:.3f}",
            r.variable or "-",
            "-" if r.signal is None else str(r.signal),
            r.kind,
            r.state or "-",
            r.detail,
        )
        for r in rows
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    lines = []
    for cells in (head, *body):
        parts = [
            c.rjust(w) if j in (1, 3) else c.ljust(w)
            for j, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        lines.append("  ".join(parts).rstrip())
    return lines
