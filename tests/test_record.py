"""The maintenance record (SQLite, WAL) and ``quadvote faults``."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import pytest
from gwkit import bench_dict, write_config

from gateway.cli import main
from gateway.errors import RecordError
from gateway.pipeline import FaultEvent
from gateway.record import APPLICATION_ID, SCHEMA_VERSION, Record, parse_since, read_events

EVENTS = [
    FaultEvent(6.71, "AOA", 2, "miscompare", "declared"),
    FaultEvent(6.71, "AOA", 2, "valid", "lost"),
    FaultEvent(7.0, "PITCH_RATE", None, "split_suspected", "declared"),
]


def test_append_log_and_reopen(tmp_path: Path) -> None:
    db = tmp_path / "rec.db"
    with Record(db) as rec:
        rec.log("start", "config/bench.yaml", t=0.0)
        rec.append(EVENTS)
        rec.append([])
    # a restart: a new Record on the same file appends after the old rows
    with Record(db) as rec:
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
    assert rows[1].wall == rows[2].wall  # one batch, one time
    assert rows[1].wall.endswith("Z") and len(rows[1].wall) == len("2024-01-01T00:00:00.000000Z")
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID


def test_record_survives_a_crash(tmp_path: Path) -> None:
    db = tmp_path / "crash.db"
    code = (
        "import os, sys\n"
        "from gateway.record import Record\n"
        "from gateway.pipeline import FaultEvent\n"
        f"r = Record({str(db)!r})\n"
        "r.log('start', 'crash test')\n"
        "r.append([FaultEvent(1.0, 'AOA', 3, 'range', 'declared')])\n"
        "os._exit(9)  # no close, no atexit\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 9, proc.stderr
    rows = read_events(db)
    assert [(r.kind, r.signal) for r in rows] == [("start", None), ("range", 3)]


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
        match=r"other\.db: not a quadvote record \(SQLite "
        r"application_id 0x0\)",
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
    with pytest.raises(RecordError, match="schema version 2 is newer"):
        Record(db)


def test_parse_since() -> None:
    now = datetime(2024, 5, 1, 12, 0, 0, tzinfo=timezone.utc)
    assert parse_since("10m", now) == "2024-05-01T11:50:00.000000Z"
    assert parse_since("2h", now) == "2024-05-01T10:00:00.000000Z"
    assert parse_since("1d", now) == "2024-04-30T12:00:00.000000Z"
    assert parse_since("30s", now) == "2024-05-01T11:59:30.000000Z"
    assert parse_since("2024-05-01T10:00:00") == "2024-05-01T10:00:00.000000Z"
    assert parse_since("2024-05-01T12:00:00+02:00") == "2024-05-01T10:00:00.000000Z"
    assert parse_since("2024-05-01T10:00:00Z") == "2024-05-01T10:00:00.000000Z"
    with pytest.raises(RecordError, match=r"--since: expected .* \(got 'yesterday'\)"):
        parse_since("yesterday")


def _filled(tmp_path: Path) -> Path:
    db = tmp_path / "rec.db"
    with Record(db) as rec:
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
        "T",
        "(s)",
        "VARIABLE",
        "SIGNAL",
        "KIND",
        "STATE",
        "DETAIL",
    ]
    assert len(lines) == 5
    assert lines[1].split()[:6] == [
        "2024-05-01T10:00:00.000000Z",
        "6.710",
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


def test_faults_cli_filters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = _filled(tmp_path)
    assert main(["faults", "--db", str(db), "--variable", "PITCH_RATE"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and "split_suspected" in lines[1]
    assert main(["faults", "--db", str(db), "--since", "2024-05-01T10:30:00"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4  # header, the 11:00 batch (2), the reload (now)
    assert main(["faults", "--db", str(db), "--since", "1h"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and "reload" in lines[1]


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


def test_faults_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["faults", "--db", str(tmp_path / "none.db")]) == 2
    assert capsys.readouterr().err.startswith("error: ")
    (tmp_path / "x.db").write_text("not sqlite at all, just text " * 40)
    assert main(["faults", "--db", str(tmp_path / "x.db")]) == 2
    assert "not a quadvote record" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["faults"])  # --db or -c is required
