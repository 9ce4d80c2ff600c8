"""The maintenance record: every fault declared or cleared, every Reset, start, stop, reload.

The paper asks for the validities to be kept for maintenance after the flight.
One SQLite file in WAL mode: a batch of events is one transaction (``append``),
``synchronous=NORMAL`` keeps every committed batch across a process crash (WAL
may lose the last batches only on a power cut). The file is marked with
``PRAGMA application_id`` (``QVOT``) and versioned with ``PRAGMA user_version``
so ``quadvote faults`` can tell a quadvote record from any other database.

Each row carries:

- ``wall``: the event's UTC wall time, ISO 8601 with microseconds and a ``Z``
  (fixed width, so text order is time order). It is the time of the event,
  not of the write: the event's cycle time ``t`` converted with the offset
  between the two clocks taken at the write, so a record written late by a
  writer thread still says when things happened.
- ``t``: the gateway's monotonic cycle time (the event's step time; for log
  entries the time of the call). It lines events up within one run, and means
  nothing across a reboot, hence ``wall``.
- ``instance``: the config's name (``bench`` for ``/etc/quadvote/bench.yaml``),
  so that rows of different gateways sharing a file can be told apart.

One writer per record: a :class:`Record` holds an exclusive ``flock`` on
``<record>-lock`` (beside SQLite's own ``-wal`` and ``-shm`` files) for as long
as it is open, and a second gateway on the same file is refused with the pid
and instance of the one holding it. Readers (``quadvote faults``) take no lock.

Reading needs no write access: a running or crashed gateway leaves the
``-wal`` and ``-shm`` files, which a read-only connection uses as they are
(SQLite 3.22+); a cleanly stopped one leaves a checkpointed file alone, which
is opened ``immutable`` when the reader cannot create the ``-shm`` beside it
(a member of the unit's group, with read access only). Permission problems
are reported as such, naming the file, its owner and mode and the user.

Schema history: version 1 had no ``instance`` column and stamped ``wall`` at
the write. An existing version 1 record is migrated in place by the first
gateway that opens it (one transaction; its rows keep their data, with an
empty instance); readers read either version.
"""

from __future__ import annotations

import errno
import fcntl
import grp
import math
import os
import pwd
import re
import sqlite3
import stat
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

from gateway.errors import RecordError

APPLICATION_ID = 0x51564F54  # "QVOT"
SCHEMA_VERSION = 2

#: the shipped unit's directories (systemd/quadvote@.service: ``ConfigurationDirectory=``
#: and ``StateDirectory=`` are both ``quadvote``)
UNIT_CONFIG_DIR = Path("/etc/quadvote")
UNIT_STATE_DIR = Path("/var/lib/quadvote")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS events (
    id       INTEGER PRIMARY KEY,
    wall     TEXT    NOT NULL,  -- the event's UTC time, e.g. 2024-05-01T12:00:00.123456Z
    t        REAL,              -- the gateway's monotonic cycle time, s
    variable TEXT,              -- NULL for start/stop/reload
    signal   INTEGER,           -- 1..4, NULL for per-variable kinds
    kind     TEXT    NOT NULL,
    state    TEXT    NOT NULL,
    detail   TEXT    NOT NULL DEFAULT '',
    instance TEXT    NOT NULL DEFAULT ''  -- the config's name, '' in rows of version 1
);
CREATE INDEX IF NOT EXISTS events_wall ON events (wall);
CREATE INDEX IF NOT EXISTS events_variable ON events (variable, wall);
"""

#: version -> the statements that take a record from it to the next version
_MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: ("ALTER TABLE events ADD COLUMN instance TEXT NOT NULL DEFAULT ''",),
}

_COLUMNS = "id, wall, t, variable, signal, kind, state, detail"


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
    instance: str = ""


# ------------------------------------------------------------------------ where it lives


def instance_name(config: Any) -> str:
    """A config's instance name: its file name without the suffix (``bench``)."""
    return Path(str(config.source)).stem or "quadvote"


def state_directory(config: Any, environ: Mapping[str, str] | None = None) -> Path | None:
    """Where the gateway keeps its state for ``config``, if anywhere but beside the config.

    Under systemd, ``$STATE_DIRECTORY`` (set by ``StateDirectory=``; the first one).
    Otherwise, for a config in the shipped unit's configuration directory
    (``/etc/quadvote``), that unit's state directory (``/var/lib/quadvote``): so
    ``quadvote faults -c /etc/quadvote/bench.yaml`` typed in a shell finds the
    record ``quadvote@bench`` writes, and a gateway started by hand on that
    config writes the same one.
    """
    env = os.environ if environ is None else environ
    state = env.get("STATE_DIRECTORY", "").split(":")[0]
    if state:
        return Path(state)
    if Path(str(config.source)).resolve().parent == UNIT_CONFIG_DIR:
        return UNIT_STATE_DIR
    return None


def record_path(config: Any, environ: Mapping[str, str] | None = None) -> Path | None:
    """Where the maintenance record of ``config`` is: the one answer for writer and readers.

    With a state directory (:func:`state_directory`; under systemd the only
    writable place with ``ProtectSystem=strict``): a record beside the config
    file (a relative ``record:``) goes into the state directory instead, and no
    ``record:`` at all means ``<state dir>/<config name>.sqlite``. Otherwise the
    config's ``record:`` as it is (none: no record).
    """
    state = state_directory(config, environ)
    source = Path(str(config.source))
    if config.record is not None:
        record = Path(config.record)
        if state is not None and record.parent == source.resolve().parent:
            return state / record.name
        return record
    if state is not None:
        return state / f"{source.stem or 'quadvote'}.sqlite"
    return None


def open_record(config: Any, environ: Mapping[str, str] | None = None) -> Record | None:
    """The record of ``config`` opened for writing, rows stamped with its instance name."""
    path = record_path(config, environ)
    return None if path is None else Record(path, instance=instance_name(config))


# ------------------------------------------------------------------------ permissions


def user_text() -> str:
    """This process's user for messages: ``alice (uid 1000)``."""
    uid = os.geteuid()
    try:
        name = pwd.getpwuid(uid).pw_name
    except KeyError:
        return f"uid {uid}"
    return f"{name} (uid {uid})"


def owner_text(st: os.stat_result) -> str:
    """``owned by quadvote:quadvote, mode 0640`` for messages."""
    try:
        user = pwd.getpwuid(st.st_uid).pw_name
    except KeyError:
        user = str(st.st_uid)
    try:
        group = grp.getgrgid(st.st_gid).gr_name
    except KeyError:
        group = str(st.st_gid)
    return f"owned by {user}:{group}, mode {stat.S_IMODE(st.st_mode):04o}"


def group_hint(st: os.stat_result, bit: int) -> str:
    """``; add alice to group quadvote ...`` when the group would have the access."""
    if not st.st_mode & bit or st.st_gid in os.getgroups() or st.st_gid == os.getegid():
        return ""
    try:
        group = grp.getgrgid(st.st_gid).gr_name
        user = pwd.getpwuid(os.geteuid()).pw_name
    except KeyError:
        return ""
    return f"; add {user} to group {group} (usermod -aG {group} {user}, then log in again)"


def permission_problem(path: Path, write: bool) -> str | None:
    """What keeps this process from reading (or writing) the record at ``path``, if anything.

    Checks the directory (enter; create files, for a writer: the ``-wal``,
    ``-shm`` and ``-lock`` files go there), the record and SQLite's side files.
    """
    me = user_text()
    parent = path.parent
    try:
        pst = os.stat(parent)
    except FileNotFoundError:
        return None  # nothing there yet: a writer creates it, a reader says "no such record"
    except NotADirectoryError:
        return f"its directory {parent} cannot be: a file is in its path"
    except PermissionError:
        return f"{me} cannot reach its directory {parent}"
    if not os.access(parent, os.X_OK):
        return f"{me} cannot enter its directory {parent} ({owner_text(pst)})" + group_hint(
            pst, stat.S_IXGRP
        )
    files = [path, Path(f"{path}-wal"), Path(f"{path}-shm")]
    for f in files:
        try:
            fst = os.stat(f)
        except FileNotFoundError:
            continue
        if not os.access(f, os.R_OK):
            return f"{me} cannot read {f.name} ({owner_text(fst)})" + group_hint(fst, stat.S_IRGRP)
        if write and not os.access(f, os.W_OK):
            return f"{me} cannot write {f.name} ({owner_text(fst)})"
    if write and not os.access(parent, os.W_OK):
        return (
            f"{me} cannot create files in its directory {parent} ({owner_text(pst)}); "
            "SQLite keeps its -wal and -shm files there"
        )
    return None


def writer_problem(path: Path) -> str | None:
    """What would keep a writer from opening (or creating) the record at ``path``, found
    without creating anything (``check-config``); None when nothing is seen."""
    if path.is_dir():
        return "is a directory"
    if path.exists() and not path.is_file():
        return "is not a regular file (a device, FIFO or socket)"
    problem = permission_problem(path, write=True)
    if problem is not None:
        return problem
    existing = path.parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent  # the directories a writer would create start here
    if existing != path.parent:
        if not existing.is_dir():
            return f"cannot create its directory: {existing} is not a directory"
        if not os.access(existing, os.W_OK | os.X_OK):
            return f"{user_text()} cannot create its directory in {existing}"
    return None


def _permission_error(path: Path, action: str, write: bool, cause: object = None) -> RecordError:
    problem = permission_problem(path, write)
    if problem is None:
        return RecordError(f"{path}: cannot {action} the record: {cause}")
    return RecordError(f"{path}: cannot {action} the record: {problem}")


# ------------------------------------------------------------------------ marks, lock


def _marks(conn: sqlite3.Connection, path: Path, action: str, write: bool) -> tuple[int, int, int]:
    """(application_id, user_version, number of schema objects); errors say the real cause."""
    try:
        app = conn.execute("PRAGMA application_id").fetchone()[0]
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        tables = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
    except sqlite3.OperationalError as exc:
        # cannot open, read-only, locked: a matter of access, not of what the file is
        raise _permission_error(path, action, write, exc) from exc
    except sqlite3.DatabaseError as exc:
        raise RecordError(f"{path}: not a quadvote record ({exc})") from exc
    return app, version, tables


def _check_marks(app: int, version: int, tables: int, path: Path, allow_new: bool) -> None:
    if app == 0 and version == 0 and tables == 0 and allow_new:
        return
    if app != APPLICATION_ID:
        raise RecordError(f"{path}: not a quadvote record (SQLite application_id {app:#x})")
    if version > SCHEMA_VERSION:
        raise RecordError(
            f"{path}: record schema version {version} is newer than this quadvote's "
            f"({SCHEMA_VERSION}); read it with a newer quadvote"
        )
    if version < 1:
        raise RecordError(f"{path}: not a quadvote record (schema version {version})")


class RecordLock:
    """An exclusive ``flock`` on ``<record>-lock``: one gateway writes one record.

    The file keeps the holder's pid and instance for the message a second one
    gets. It is left in place on release (removing it would let two holders
    race); the kernel drops the lock when the holder exits, however it exits.
    """

    def __init__(self, record: Path, instance: str) -> None:
        self.path = Path(f"{record}-lock")
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o640)
        except OSError as exc:
            raise _permission_error(record, "lock", True, exc.strerror) from exc
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(self.fd, 200, 0).decode("utf-8", "replace").split()
            os.close(self.fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise RecordError(f"{record}: cannot lock the record: {exc.strerror}") from exc
            who = (
                f"pid {holder[0]}, instance {holder[1]}"
                if len(holder) >= 2
                else (f"pid {holder[0]}" if holder else "pid unknown")
            )
            raise RecordError(
                f"{record}: the record is held by another running quadvote ({who}); "
                "give each gateway its own record:"
            ) from None
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{os.getpid()} {instance or '-'}\n".encode(), 0)

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)  # closing drops the flock
            self.fd = -1


# ------------------------------------------------------------------------ writing


class Record:
    """An open maintenance record, created (or migrated) if need be, held for writing.

    ``instance`` stamps every row (:func:`instance_name` of the config);
    ``clock`` is the clock the events' ``t`` come from (the loop's), used to
    turn them into wall times.
    """

    def __init__(
        self,
        path: str | Path,
        instance: str = "",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.instance = instance
        self.clock = clock
        problem = permission_problem(self.path, write=True)
        if problem is not None:
            raise RecordError(f"{self.path}: cannot open the record for writing: {problem}")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecordError(
                f"{self.path}: cannot create the record's directory: {exc.strerror} "
                f"(running as {user_text()})"
            ) from exc
        self._lock = RecordLock(self.path, instance)
        try:
            self.conn = sqlite3.connect(str(self.path), isolation_level=None, timeout=5.0)
        except sqlite3.Error as exc:
            self._lock.release()
            raise _permission_error(self.path, "open", True, exc) from exc
        try:
            app, version, tables = _marks(self.conn, self.path, "open", True)
            _check_marks(app, version, tables, self.path, allow_new=True)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=NORMAL")
            if tables == 0:
                self._create()
            elif version < SCHEMA_VERSION:
                self._migrate(version)
        except RecordError:
            self.close()
            raise
        except sqlite3.OperationalError as exc:
            self.close()
            raise _permission_error(self.path, "use", True, exc) from exc
        except sqlite3.Error as exc:
            self.close()
            raise RecordError(f"{self.path}: cannot use the record: {exc}") from exc

    def _create(self) -> None:
        with self.conn:
            self.conn.execute("BEGIN IMMEDIATE")
            for stmt in filter(None, (s.strip() for s in _SCHEMA.split(";"))):
                self.conn.execute(stmt)
            self.conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            self.conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def _migrate(self, version: int) -> None:
        """Bring an older record up to :data:`SCHEMA_VERSION` in one transaction."""
        start = version
        with self.conn:
            self.conn.execute("BEGIN IMMEDIATE")
            while version < SCHEMA_VERSION:
                for stmt in _MIGRATIONS[version]:
                    self.conn.execute(stmt)
                version += 1
            self.conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        self.log(
            "migrated",
            f"record schema {start} -> {SCHEMA_VERSION}: rows before this one have no instance "
            "and their time is that of the write",
        )

    def wall_of(self, t: float | None, now_wall: float, now_clock: float) -> str:
        """The UTC wall time of cycle time ``t`` (``now_*``: both clocks read together)."""
        when = now_wall if t is None or not math.isfinite(t) else now_wall - (now_clock - t)
        try:
            return iso_utc(datetime.fromtimestamp(when, timezone.utc))
        except (OverflowError, OSError, ValueError):
            return iso_utc(datetime.fromtimestamp(now_wall, timezone.utc))

    def append(self, events: Sequence[Any], wall: str | None = None, detail: str = "") -> None:
        """Append a batch of :class:`~gateway.core.pipeline.FaultEvent` in one transaction.

        ``wall`` stamps every row with one given time (tests, imports, a replay: the log's
        time); by default each row gets its event's own wall time. ``detail``: one line
        kept with each row (a replay: the log's file name).
        """
        if not events:
            return
        now_wall, now_clock = time.time(), self.clock()
        rows = [
            (
                wall or self.wall_of(e.t, now_wall, now_clock),
                e.t,
                e.variable,
                e.signal,
                e.kind,
                e.state,
                (getattr(e, "detail", "") or detail).replace("\n", " "),
                self.instance,
            )
            for e in events
        ]
        self._write(rows)

    def log(
        self, kind: str, detail: str = "", t: float | None = None, variable: str | None = None
    ) -> None:
        """A start/stop/reload/reset/error entry (``detail``: free text, one line)."""
        now_wall, now_clock = time.time(), self.clock()
        if t is None:
            t = now_clock
        wall = self.wall_of(t, now_wall, now_clock)
        row = (wall, t, variable, None, kind, "", detail.replace("\n", " "), self.instance)
        self._write([row])

    def rows(self) -> list[tuple[Any, ...]]:
        """Every row, oldest first, as :meth:`insert` takes them (the record's writer
        copies a record that vanished from its path into the one it makes again)."""
        try:
            cur = self.conn.execute(
                "SELECT wall, t, variable, signal, kind, state, detail, instance FROM events "
                "ORDER BY id"
            )
            return [tuple(r) for r in cur]
        except sqlite3.Error as exc:
            raise RecordError(f"{self.path}: cannot read the record: {exc}") from exc

    def insert(self, rows: list[tuple[Any, ...]]) -> None:
        """Rows as :meth:`rows` gives them, in one transaction."""
        if rows:
            self._write(rows)

    def _write(self, rows: list[tuple[Any, ...]]) -> None:
        try:
            with self.conn:
                self.conn.execute("BEGIN")
                self.conn.executemany(
                    "INSERT INTO events (wall, t, variable, signal, kind, state, detail, "
                    "instance) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                    rows,
                )
        except sqlite3.Error as exc:
            raise RecordError(f"{self.path}: cannot write the record: {exc}") from exc

    def close(self) -> None:
        conn = getattr(self, "conn", None)
        if conn is not None:
            conn.close()
        self._lock.release()

    def __enter__(self) -> Record:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------ reading

_RELATIVE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([smhdw])\s*$")
_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400, "w": 7 * 86400}
_SINCE_HELP = "an ISO 8601 date or time (UTC if no zone) or a duration like 10m, 2h, 1d, 3w"


def parse_since(text: str, now: datetime | None = None) -> str:
    """``10m``, ``2h``, ``30s``, ``1d``, ``3w`` ago, or an ISO 8601 date or time -> ISO UTC.

    A date alone is its midnight UTC; a time without a zone is UTC.
    """
    now = now or datetime.now(timezone.utc)
    m = _RELATIVE.match(text)
    if m:
        try:
            return iso_utc(now - timedelta(seconds=float(m.group(1)) * _UNITS[m.group(2)]))
        except (OverflowError, ValueError):
            raise RecordError(
                f"--since: {text.strip()} ago is before the year 1; give a shorter duration "
                "or a date"
            ) from None
    try:
        when = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError:
        raise RecordError(f"--since: expected {_SINCE_HELP} (got {text!r})") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    try:
        return iso_utc(when)
    except (OverflowError, ValueError):
        raise RecordError(f"--since: {text!r} is out of range") from None


def _open_ro(p: Path, immutable: bool = False) -> sqlite3.Connection:
    uri = f"file:{p}?mode=ro" + ("&immutable=1" if immutable else "")
    conn = sqlite3.connect(uri, uri=True, timeout=5.0)
    try:
        conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
    except sqlite3.Error:
        conn.close()
        raise
    return conn


def _connect_reader(p: Path) -> sqlite3.Connection:
    """A read-only connection that needs no write access (see the module docstring)."""
    try:
        return _open_ro(p)
    except sqlite3.OperationalError as exc:
        wal = Path(f"{p}-wal")
        stopped = not wal.exists() or wal.stat().st_size == 0
        if permission_problem(p, write=False) is None and stopped:
            # stopped cleanly: everything is in the main file, and this user may not
            # create the -shm beside it: read the file as it is
            try:
                return _open_ro(p, immutable=True)
            except sqlite3.OperationalError:
                pass
            except sqlite3.DatabaseError as exc2:
                raise RecordError(f"{p}: not a quadvote record ({exc2})") from exc2
        raise _permission_error(p, "read", False, exc) from exc
    except sqlite3.DatabaseError as exc:
        raise RecordError(f"{p}: not a quadvote record ({exc})") from exc


def _exists(p: Path) -> bool:
    try:
        os.stat(p)
    except FileNotFoundError:
        return False
    except PermissionError:
        raise _permission_error(p, "read", False) from None
    return True


def read_events(
    path: str | Path,
    since: str | None = None,
    variable: str | None = None,
    instance: str | None = None,
) -> list[Row]:
    """The record's rows, oldest first (``since``: ISO UTC as from :func:`parse_since`).

    A ``variable`` or ``instance`` that the record has never seen is an error
    listing those it has (an empty answer would look like "no faults").
    """
    p = Path(path)
    if not _exists(p) or not p.is_file():
        raise RecordError(f"{p}: no such record (is `record:` set in the config?)")
    conn = _connect_reader(p)
    try:
        app, version, tables = _marks(conn, p, "read", False)
        _check_marks(app, version, tables, p, allow_new=False)
        inst = "instance" if version >= 2 else "'' AS instance"
        sql = f"SELECT {_COLUMNS}, {inst} FROM events"
        where, args = [], []
        if since is not None:
            where.append("wall >= ?")
            args.append(since)
        if variable is not None:
            where.append("variable = ?")
            args.append(variable)
        if instance is not None:
            where.append(f"{inst.split()[0]} = ?")
            args.append(instance)
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY id"
        rows = [Row(*r) for r in conn.execute(sql, args)]
        if not rows:
            _check_known(conn, p, "variable", "variable", variable)
            _check_known(conn, p, "instance", inst.split()[0] if version >= 2 else "''", instance)
        return rows
    except sqlite3.Error as exc:
        raise RecordError(f"{p}: cannot read the record: {exc}") from exc
    finally:
        conn.close()


def _check_known(
    conn: sqlite3.Connection, p: Path, what: str, column: str, value: str | None
) -> None:
    if value is None:
        return
    known = [
        r[0]
        for r in conn.execute(f"SELECT DISTINCT {column} FROM events ORDER BY 1")
        if r[0] is not None and r[0] != ""
    ]
    if value not in known:
        listed = ", ".join(known) if known else "none"
        raise RecordError(f"{p}: no {what} {value!r} is recorded ({what}s recorded: {listed})")


def format_table(rows: Iterable[Row], monotonic: bool = False) -> list[str]:
    """Aligned text lines: a header, then one line per row (``monotonic``: the ``t`` column)."""
    head = ["TIME (UTC)", "INSTANCE", "VARIABLE", "SIGNAL", "KIND", "STATE", "DETAIL"]
    right = {3}
    if monotonic:
        head.insert(1, "T (s)")
        right = {1, 4}
    body = []
    for r in rows:
        cells = [
            r.wall,
            r.instance or "-",
            r.variable or "-",
            "-" if r.signal is None else str(r.signal),
            r.kind,
            r.state or "-",
            r.detail,
        ]
        if monotonic:
            cells.insert(1, "" if r.t is None else f"{r.t:.3f}")
        body.append(cells)
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    lines = []
    for cells in (head, *body):
        parts = [
            c.rjust(w) if j in right else c.ljust(w)
            for j, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        lines.append("  ".join(parts).rstrip())
    return lines
