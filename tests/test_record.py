"""The maintenance record (SQLite, WAL) and ``quadvote faults``."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import pytest
from kit import ROOT, bench_dict, write_config

import gateway.files.record as record_module
from gateway.cli import main
from gateway.core.pipeline import FaultEvent
from gateway.errors import RecordError
from gateway.files.config import load_config
from gateway.files.record import (
    APPLICATION_ID,
    SCHEMA_VERSION,
    Record,
    instance_name,
    open_record,
    parse_since,
    read_events,
    record_path,
)

EVENTS = [
    FaultEvent(6.71, "AOA", 2, "miscompare", "declared"),
    FaultEvent(6.71, "AOA", 2, "valid", "lost"),
    FaultEvent(7.0, "PITCH_RATE", None, "split_suspected", "declared"),
]
V1_RECORD = ROOT / "tests" / "fixtures" / "record_v1.sqlite"


def test_append_log_and_reopen(tmp_path: Path) -> None:
    db = tmp_path / "rec.db"
    with Record(db, instance="bench") as rec:
        rec.log("start", "config/bench.yaml", t=0.0)
        rec.append(EVENTS)
        rec.append([])
    # a restart: a new Record on the same file appends after the old rows
    with Record(db, instance="bench") as rec:
        rec.log("start", "again", t=100.0)
        rec.append([FaultEvent(101.0, "AOA", None, "reset", "applied")])
        rec.log("stop", "SIGTERM")
    rows = read_events(db)
    assert [(r.kind, r.state) for r in rows] == [
        ("start", ""),
        ("miscompare", "declared"),
        ("valid", "lost"),
        ("split_suspected", "declared"),
        ("start", ""),
        ("reset", "applied"),
        ("stop", ""),
    ]
    assert rows[1].variable == "AOA" and rows[1].signal == 2 and rows[1].t == 6.71
    assert rows[3].signal is None
    assert {r.instance for r in rows} == {"bench"}
    assert rows[1].wall == rows[2].wall  # one cycle, one time
    assert rows[1].wall.endswith("Z") and len(rows[1].wall) == len("2024-01-01T00:00:00.000000Z")
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID


def test_wall_time_is_the_events_own(tmp_path: Path) -> None:
    """The wall time is that of the cycle, not of the write (a writer thread writes late)."""
    clock = {"now": 1000.0}
    with Record(tmp_path / "rec.db", instance="x", clock=lambda: clock["now"]) as rec:
        before = datetime.now(timezone.utc)
        rec.append([FaultEvent(940.0, "AOA", 1, "range", "declared")])  # 60 s ago
        rec.log("reload", "later", t=970.0)  # 30 s ago
        rec.log("stop", "now")
        after = datetime.now(timezone.utc)
    rows = read_events(tmp_path / "rec.db")

    def wall(r: Any) -> datetime:
        return datetime.fromisoformat(r.wall.replace("Z", "+00:00"))

    assert before - timedelta(seconds=60.5) <= wall(rows[0]) <= after - timedelta(seconds=59.5)
    assert before - timedelta(seconds=30.5) <= wall(rows[1]) <= after - timedelta(seconds=29.5)
    assert before <= wall(rows[2]) <= after and rows[2].t == 1000.0


def test_record_survives_a_crash(tmp_path: Path) -> None:
    db = tmp_path / "crash.db"
    code = (
        "import os, sys\n"
        "from gateway.files.record import Record\n"
        "from gateway.core.pipeline import FaultEvent\n"
        f"r = Record({str(db)!r}, instance='bench')\n"
        "r.log('start', 'crash test')\n"
        "r.append([FaultEvent(1.0, 'AOA', 3, 'range', 'declared')])\n"
        "os._exit(9)  # no close, no atexit\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 9, proc.stderr
    rows = read_events(db)
    assert [(r.kind, r.signal) for r in rows] == [("start", None), ("range", 3)]
    Record(db).close()  # the dead writer's lock went with it


def test_one_writer_per_record(tmp_path: Path) -> None:
    db = tmp_path / "rec.db"
    first = Record(db, instance="bench")
    try:
        with pytest.raises(RecordError) as info:
            Record(db, instance="flight")
        msg = str(info.value)
        assert f"pid {os.getpid()}, instance bench" in msg and "held by another running" in msg
        assert "\n" not in msg
        assert read_events(db) == []  # readers take no lock
    finally:
        first.close()
    with Record(db, instance="flight") as rec:
        rec.log("start")
    assert [r.instance for r in read_events(db)] == ["flight"]


def test_not_a_record(tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello\n" * 100)
    with pytest.raises(RecordError, match=r"notes\.txt: not a quadvote record"):
        read_events(text)
    with pytest.raises(RecordError, match=r"notes\.txt: not a quadvote record"):
        Record(text)
    other = tmp_path / "other.db"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE t (x)")
    conn.commit()
    conn.close()
    with pytest.raises(
        RecordError,
        match=r"other\.db: not a quadvote record \(SQLite application_id 0x0\)",
    ):
        read_events(other)
    with pytest.raises(RecordError, match="not a quadvote record"):
        Record(other)
    with pytest.raises(RecordError, match=r"missing\.db: no such record"):
        read_events(tmp_path / "missing.db")


def test_newer_schema_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "new.db"
    Record(db).close()
    conn = sqlite3.connect(db)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    with pytest.raises(RecordError, match=f"schema version {SCHEMA_VERSION + 1} is newer"):
        Record(db)
    with pytest.raises(RecordError, match=f"schema version {SCHEMA_VERSION + 1} is newer"):
        read_events(db)


def test_version_1_record_is_read_and_migrated(tmp_path: Path) -> None:
    """A record written by quadvote 0.1 (schema 1, a real file) loses nothing."""
    db = tmp_path / "old.sqlite"
    shutil.copy(V1_RECORD, db)
    old = read_events(db)  # a reader does not migrate
    assert [(r.kind, r.t, r.instance) for r in old] == [
        ("start", 672.0, ""),
        ("miscompare", 672.628, ""),
        ("valid", 672.628, ""),
        ("reset", 680.5, ""),
        ("stop", 690.0, ""),
    ]
    assert sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == 1
    with Record(db, instance="bench") as rec:
        rec.append([FaultEvent(1.0, "AOA", 2, "miscompare", "cleared")])
    rows = read_events(db)
    assert rows[: len(old)] == old  # every old row as it was
    assert [(r.kind, r.instance) for r in rows[len(old) :]] == [
        ("migrated", "bench"),
        ("miscompare", "bench"),
    ]
    assert "schema 1 -> 2" in rows[len(old)].detail
    assert sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    with pytest.raises(RecordError, match=r"no instance 'flight' is recorded \(.*: bench\)"):
        read_events(db, instance="flight")


def test_parse_since() -> None:
    now = datetime(2024, 5, 1, 12, 0, 0, tzinfo=timezone.utc)
    assert parse_since("10m", now) == "2024-05-01T11:50:00.000000Z"
    assert parse_since("2h", now) == "2024-05-01T10:00:00.000000Z"
    assert parse_since("1d", now) == "2024-04-30T12:00:00.000000Z"
    assert parse_since("2w", now) == "2024-04-17T12:00:00.000000Z"
    assert parse_since("30s", now) == "2024-05-01T11:59:30.000000Z"
    assert parse_since("2024-05-01T10:00:00") == "2024-05-01T10:00:00.000000Z"
    assert parse_since("2024-05-01T12:00:00+02:00") == "2024-05-01T10:00:00.000000Z"
    assert parse_since("2024-05-01T10:00:00Z") == "2024-05-01T10:00:00.000000Z"
    assert parse_since("2024-05-01") == "2024-05-01T00:00:00.000000Z"  # a date alone
    assert parse_since("2024-05-01 10:30") == "2024-05-01T10:30:00.000000Z"
    with pytest.raises(RecordError, match=r"--since: expected .* \(got 'yesterday'\)"):
        parse_since("yesterday")
    # probe: 99999999d was an OverflowError traceback
    for text in ("99999999d", "9" * 400 + "s"):
        with pytest.raises(RecordError, match=r"--since: .* is before the year 1"):
            parse_since(text, now)


def _filled(tmp_path: Path) -> Path:
    db = tmp_path / "rec.db"
    with Record(db, instance="bench") as rec:
        rec.append(EVENTS[:1], wall="2024-05-01T10:00:00.000000Z")
        rec.append(EVENTS[1:], wall="2024-05-01T11:00:00.000000Z")
        rec.log("reload", "config/bench.yaml")
    return db


def test_faults_cli_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = _filled(tmp_path)
    assert main(["faults", "--db", str(db)]) == 0
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert lines[0].split() == [
        "TIME",
        "(UTC)",
        "INSTANCE",
        "VARIABLE",
        "SIGNAL",
        "KIND",
        "STATE",
        "DETAIL",
    ]
    assert len(lines) == 5
    assert lines[1].split()[:6] == [
        "2024-05-01T10:00:00.000000Z",
        "bench",
        "AOA",
        "2",
        "miscompare",
        "declared",
    ]
    # aligned: every column starts at the same offset in every line
    col = lines[0].index("KIND")
    assert all(
        line[col:].split()[0] in ("KIND", "miscompare", "valid", "split_suspected", "reload")
        for line in lines
    )
    assert "4 entries in" in out.err
    # the monotonic time only when asked for: it means nothing across a reboot
    assert main(["faults", "--db", str(db), "--monotonic"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[2:4] == ["T", "(s)"] and lines[1].split()[1] == "6.710"


def test_faults_cli_filters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = _filled(tmp_path)
    assert main(["faults", "--db", str(db), "--variable", "PITCH_RATE"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and "split_suspected" in lines[1]
    assert main(["faults", "--db", str(db), "--since", "2024-05-01T10:30:00"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4  # header, the 11:00 batch (2), the reload (now)
    assert main(["faults", "--db", str(db), "--since", "2024-05-02"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 2  # header, the reload (now)
    assert main(["faults", "--db", str(db), "--since", "1h"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and "reload" in lines[1]
    assert main(["faults", "--db", str(db), "--instance", "bench"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 5
    # a known variable with nothing in the window: an empty table, no error
    assert main(["faults", "--db", str(db), "--variable", "AOA", "--since", "1h"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 1


def test_faults_cli_unknown_variable_or_instance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: --variable NOPE listed 0 entries, as if NOPE had no faults."""
    db = _filled(tmp_path)
    assert main(["faults", "--db", str(db), "--variable", "NOPE"]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"error: {db}: no variable 'NOPE' is recorded (variables recorded: AOA, PITCH_RATE)\n"
    )
    assert main(["faults", "--db", str(db), "--instance", "flight"]) == 2
    assert "no instance 'flight' is recorded (instances recorded: bench)" in (
        capsys.readouterr().err
    )
    assert main(["faults", "--db", str(db), "--since", "99999999d"]) == 2
    assert capsys.readouterr().err.startswith("error: --since: 99999999d ago is before")


def test_faults_cli_from_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _filled(tmp_path)
    data = bench_dict()
    data["record"] = "rec.db"
    cfg = write_config(tmp_path, data)
    assert main(["faults", "-c", str(cfg)]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 5
    data["record"] = None
    cfg = write_config(tmp_path, data, "norec.yaml")
    assert main(["faults", "-c", str(cfg)]) == 2
    assert "record: not set" in capsys.readouterr().err


@pytest.fixture
def unit_dirs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path]:
    """The unit's /etc/quadvote and /var/lib/quadvote, moved into tmp_path."""
    etc, state = tmp_path / "etc" / "quadvote", tmp_path / "var" / "lib" / "quadvote"
    etc.mkdir(parents=True)
    state.mkdir(parents=True)
    monkeypatch.setattr(record_module, "UNIT_CONFIG_DIR", etc)
    monkeypatch.setattr(record_module, "UNIT_STATE_DIR", state)
    monkeypatch.delenv("STATE_DIRECTORY", raising=False)
    return etc, state


def test_faults_finds_the_units_record(
    unit_dirs: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: `faults -c /etc/quadvote/bench.yaml` did not apply the daemon's mapping."""
    etc, state = unit_dirs
    data = bench_dict()
    data["record"] = "bench.db"  # beside the config, as in config/bench.yaml
    cfg = write_config(etc, data, "bench.yaml")
    config = load_config(cfg)
    # the daemon under systemd (STATE_DIRECTORY set) and faults in a shell agree
    daemon = record_path(config, {"STATE_DIRECTORY": str(state)})
    assert daemon == record_path(config, {}) == state / "bench.db"
    rec = open_record(config, {"STATE_DIRECTORY": str(state)})
    assert rec is not None
    with rec:
        rec.append(EVENTS)
    assert main(["faults", "-c", str(cfg)]) == 0
    out = capsys.readouterr()
    assert len(out.out.splitlines()) == 4 and str(state / "bench.db") in out.err
    assert {r.instance for r in read_events(state / "bench.db")} == {"bench"}
    data["record"] = None  # no record: <state dir>/<instance>.sqlite
    config = load_config(write_config(etc, data, "flight.yaml"))
    assert record_path(config, {}) == state / "flight.sqlite"
    assert instance_name(config) == "flight"


# ------------------------------------------------------------------ other users (root only)


def _as_user(uid: int, gid: int, groups: list[int], fn: Callable[[], str]) -> str:
    """``fn()`` in a forked child running as ``uid``/``gid``; its result or ``ERR <message>``."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover (the child)
        os.close(r)
        try:
            os.setgroups(groups)
            os.setgid(gid)
            os.setuid(uid)
            out = fn()
        except RecordError as exc:
            out = f"ERR {exc}"
        except BaseException as exc:
            out = f"CRASH {type(exc).__name__}: {exc}"
        os.write(w, out.encode())
        os._exit(0)
    os.close(w)
    chunks = []
    while chunk := os.read(r, 65536):
        chunks.append(chunk)
    os.close(r)
    os.waitpid(pid, 0)
    return b"".join(chunks).decode()


NOBODY = 65534
GROUP = 100  # "users" on Debian: stands for the unit's group


needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="needs root to act as other users")


@pytest.fixture
def open_dir() -> Iterator[Path]:
    """A directory other users can enter (pytest's tmp_path is root's alone)."""
    d = Path(tempfile.mkdtemp(prefix="quadvote-test-"))
    d.chmod(0o755)
    yield d
    shutil.rmtree(d)


@pytest.fixture
def state_dir(open_dir: Path) -> Path:
    """A state directory as the unit leaves it: 0750, the record 0640, group GROUP."""
    d = open_dir / "state"
    d.mkdir(mode=0o750)
    os.chown(d, 0, GROUP)
    return d


def _kinds() -> Callable[[Path], Callable[[], str]]:
    return lambda db: lambda: ",".join(r.kind for r in read_events(db))


@needs_root
def test_group_member_reads_a_stopped_and_a_running_record(state_dir: Path) -> None:
    """Probe: a non-owner was told "not a quadvote record" on a stopped WAL record."""
    db = state_dir / "bench.sqlite"
    old = os.umask(0o027)
    try:
        with Record(db, instance="bench") as rec:
            rec.append(EVENTS[:1])
        os.chown(db, 0, GROUP)
        assert not Path(f"{db}-wal").exists()  # stopped cleanly: checkpointed
        read = _kinds()(db)
        assert _as_user(NOBODY, NOBODY, [GROUP], read) == "miscompare"
        # running (the -wal and -shm files exist, the reader may not write them)
        with Record(db, instance="bench") as rec:
            rec.append(EVENTS[1:2])
            for side in ("-wal", "-shm"):
                os.chown(f"{db}{side}", 0, GROUP)
            assert _as_user(NOBODY, NOBODY, [GROUP], read) == "miscompare,valid"
    finally:
        os.umask(old)
    # not in the group: the real cause, not "not a quadvote record"
    msg = _as_user(NOBODY, NOBODY, [], read)
    assert msg.startswith(f"ERR {db}: cannot read the record: nobody (uid 65534) cannot enter")
    assert "mode 0750" in msg and "add nobody to group users" in msg


@needs_root
def test_daemon_as_nobody_on_a_root_owned_record(open_dir: Path) -> None:
    """Probe: the daemon as `nobody` on a root-owned record was told "not a quadvote record"."""
    db = open_dir / "bench.sqlite"
    Record(db).close()
    db.chmod(0o644)
    msg = _as_user(NOBODY, NOBODY, [], lambda: (Record(db), "opened")[1])
    assert msg == (
        f"ERR {db}: cannot open the record for writing: nobody (uid 65534) cannot write "
        "bench.sqlite (owned by root:root, mode 0644)"
    )
    # readable by all: reading works all the same (stopped: opened immutable)
    assert _as_user(NOBODY, NOBODY, [], lambda: str(len(read_events(db)))) == "0"
    db.chmod(0o666)  # the file is writable, its directory is not: -wal and -shm go there
    msg = _as_user(NOBODY, NOBODY, [], lambda: (Record(db), "opened")[1])
    assert "cannot create files in its directory" in msg and "-wal and -shm" in msg
