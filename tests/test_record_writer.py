"""The record writer: a queue the loop never waits on, a thread that writes it, nothing lost."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest
from kit import make_rig, wait_for

from gateway.core.pipeline import FaultEvent
from gateway.daemon.record_writer import RecordWriter
from gateway.errors import RecordError
from gateway.files.record import Record, read_events


def quick_lock(path: Path):  # type: ignore[no-untyped-def]
    """An opener of a Record that gives up on a lock after 20 ms (SQLite's wait is 5 s):
    the writer's retries show at once."""

    def opener() -> Record:
        record = Record(path)
        record.conn.execute("PRAGMA busy_timeout = 20")
        return record

    return opener


def event(k: int) -> FaultEvent:
    return FaultEvent(0.01 * k, "AOA", 1 + k % 4, "miscompare", "declared")


def test_entries_are_written_in_order_and_close_loses_none(tmp_path: Path) -> None:
    path = tmp_path / "rec.sqlite"
    with RecordWriter(path) as writer:
        writer.log("start", "test", t=1.0)
        for k in range(200):
            assert writer.append([event(k), event(k + 1)])
        writer.log("stop", "done", t=2.0)
    rows = read_events(path)
    assert rows[0].kind == "start" and rows[-1].kind == "stop"
    assert len(rows) == 2 + 400 and writer.stats.written == writer.stats.entries == 202
    assert [r.t for r in rows[1:5]] == pytest.approx([0.0, 0.01, 0.01, 0.02])


def test_a_locked_record_delays_rows_and_a_full_queue_is_counted(tmp_path: Path) -> None:
    path = tmp_path / "rec.sqlite"
    writer = RecordWriter(path, maxsize=2, opener=quick_lock(path))
    lock = sqlite3.connect(str(path), isolation_level=None)
    lock.execute("BEGIN EXCLUSIVE")
    try:
        writer.log("start", t=0.0)  # taken by the writer, refused by the lock, retried
        assert wait_for(lambda: writer.stats.retries >= 1)
        assert writer.append([event(1)]) and writer.append([event(2)])  # the queue: 2
        assert not writer.append([event(3)])  # full: dropped, counted, never blocking
        assert not writer.log("reload", t=0.5)
        assert writer.stats.dropped == 2 and writer.stats.written == 0
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    writer.close()
    assert [r.kind for r in read_events(path)] == ["start", "miscompare", "miscompare"]
    assert writer.stats.written == 3 and writer.stats.errors == 0


def test_close_gives_up_on_a_lock_that_stays_and_says_so(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "rec.sqlite"
    writer = RecordWriter(path, opener=quick_lock(path))
    lock = sqlite3.connect(str(path), isolation_level=None)
    lock.execute("BEGIN EXCLUSIVE")
    try:
        for k in range(5):
            writer.append([event(k)])
        writer.close(timeout=0.3)
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    assert writer.stats.errors == 5 and writer.stats.written == 0
    assert "5 lost to errors" in caplog.text


def test_a_record_that_cannot_be_opened_is_an_error_at_start(tmp_path: Path) -> None:
    (tmp_path / "dir.sqlite").mkdir()
    with pytest.raises(RecordError, match=r"dir\.sqlite: cannot"):
        RecordWriter(tmp_path / "dir.sqlite")


def test_the_loop_reports_a_full_queue_in_its_status_and_counters(tmp_path: Path) -> None:
    writer = RecordWriter(tmp_path / "rec.sqlite")
    rig = make_rig("timer", record=writer)
    try:
        writer.stats.dropped = 3  # as three appends to a full queue leave it
        assert rig.loop.counters()["record_dropped"] == 3
        assert "record: 3 entries dropped" in rig.loop.status_text()
        assert "record: 3 entries dropped" in rig.loop.summary_text()
    finally:
        rig.bus.shutdown()
        writer.close()


# ------------------------------------------------------- the record vanishing from its path


def record_files(path: Path) -> list[Path]:
    """The record and SQLite's side files beside it (and the writer's lock)."""
    return [path, *(Path(f"{path}{s}") for s in ("-wal", "-shm", "-lock"))]


def started_then_deleted(writer: RecordWriter) -> None:
    """A start row written, then every file of the record deleted."""
    writer.log("start", "", t=1.0)
    assert wait_for(lambda: writer.stats.written == 1)
    for p in record_files(writer.path):
        p.unlink()


def kinds(path: Path) -> list[str]:
    return [r.kind for r in read_events(path)]


def said(caplog: pytest.LogCaptureFixture, text: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if text in r.getMessage()]


def test_a_deleted_record_is_made_again_with_every_row(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Found by the probes: deleting the record's files while the daemon ran gave no
    warning, and every later row was lost."""
    path = tmp_path / "rec.sqlite"
    with RecordWriter(path) as writer:
        writer.log("start", "", t=1.0)
        writer.append([event(0)])
        assert wait_for(lambda: writer.stats.written == 2)
        for p in record_files(path):
            p.unlink(missing_ok=True)
        assert wait_for(lambda: writer.stats.recreated == 1)  # noticed while idle, too
        writer.append([event(1)])
        writer.log("stop", "", t=2.0)
    assert kinds(path) == ["start", "miscompare", "miscompare", "stop"]
    assert writer.stats.dropped == 0 and writer.stats.errors == 0
    assert len(said(caplog, "was deleted while the gateway runs")) == 1
    assert len(said(caplog, "made again (it was deleted) with the 2 rows")) == 1


@pytest.mark.parametrize("how", ["file", "directory"])
def test_a_record_whose_path_is_taken_counts_drops_until_it_is_free_and_keeps_them(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, how: str
) -> None:
    """Replaced by a text file or by a directory: said once, the entries counted as
    dropped (not in the record at its path) but kept, and the record made again with all
    of them once the path is free; the text file is never written over."""
    path = tmp_path / "rec.sqlite"
    with RecordWriter(path) as writer:
        started_then_deleted(writer)
        if how == "file":
            text = tmp_path / "notes.txt"
            text.write_text("my notes\n")
            os.replace(text, path)
        else:
            path.mkdir()
        for k in range(3):
            writer.append([event(k)])
        assert wait_for(lambda: writer.stats.away == 3)
        if how == "file":
            assert path.read_text() == "my notes\n"
            path.unlink()
        else:
            path.rmdir()
        assert wait_for(lambda: writer.stats.recreated == 1)
        writer.log("stop", "", t=2.0)
    assert kinds(path) == ["start", "miscompare", "miscompare", "miscompare", "stop"]
    replaced = "another file" if how == "file" else "a directory"
    assert len(said(caplog, f"was replaced by {replaced} while the gateway runs")) == 1
    assert len(said(caplog, "counted as not in the record, until the path is free again")) == 1
    assert writer.stats.missing == 3 and writer.stats.dropped == 0


def test_a_record_still_away_at_the_stop_has_its_rows_saved_beside_it(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "rec.sqlite"
    with RecordWriter(path) as writer:
        started_then_deleted(writer)
        path.mkdir()
        writer.append([event(0)])
        writer.log("stop", "", t=2.0)
    (saved,) = (p for p in tmp_path.glob("rec.sqlite.saved-*") if "-" not in p.name[19:])
    assert saved.is_file() and kinds(saved) == ["start", "miscompare", "stop"]
    assert said(caplog, f"its 3 rows are saved in {saved}")


def test_a_record_overwritten_in_place_is_said_once_and_not_written_over(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """``cp notes.txt rec.sqlite``: the same file, no longer a database. Said once (not
    one error a row), the entries counted as dropped, the file left as it is; made again
    once it is gone."""
    path = tmp_path / "rec.sqlite"
    with RecordWriter(path) as writer:
        writer.log("start", "", t=1.0)
        assert wait_for(lambda: writer.stats.written == 1)
        with open(path, "r+b") as f:  # same inode
            f.write(b"my notes, not a database\n" * 400)
        for p in record_files(path)[1:3]:
            p.unlink(missing_ok=True)
        for k in range(5):
            writer.append([event(k)])
        assert wait_for(lambda: writer.stats.dropped == 5)
        assert path.read_bytes().startswith(b"my notes")
        path.unlink()
        assert wait_for(lambda: writer.stats.recreated == 1)
        writer.log("stop", "", t=2.0)
    assert kinds(path) == ["stop"]
    assert len(said(caplog, "no longer a SQLite database while the gateway runs")) == 1
    assert writer.stats.errors == 0
