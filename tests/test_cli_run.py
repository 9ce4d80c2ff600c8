"""``quadvote run`` as its own process and ``quadvote demo``: signals, notify, the record.

These run the daemon on the wall clock (marker ``realtime``): they assert what a
slow, loaded machine still shows, with timeouts of many seconds.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from kit import write_config

from gateway.files.record import read_events

QUADVOTE = [sys.executable, "-m", "gateway"]


class Notify:
    """A real NOTIFY_SOCKET for a child process."""

    def __init__(self, tmp: Path) -> None:
        self.path = str(tmp / "notify.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.seen: list[str] = []

    def wait_for(self, prefix: str, timeout: float = 20.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.sock.settimeout(max(0.01, end - time.monotonic()))
            try:
                text = self.sock.recv(4096).decode()
            except TimeoutError:
                break
            self.seen.append(text)
            if any(line.startswith(prefix) for line in text.splitlines()):
                return text
        raise AssertionError(f"no {prefix!r} from the gateway; got {self.seen}")

    def close(self) -> None:
        self.sock.close()


@contextlib.contextmanager
def running(config: Path, notify: Notify, *extra: str) -> Iterator[subprocess.Popen[str]]:
    """``quadvote run`` as a child with ``notify`` as its NOTIFY_SOCKET; killed if the test
    leaves it running, and the socket closed."""
    env = {k: v for k, v in os.environ.items() if k not in ("JOURNAL_STREAM", "STATE_DIRECTORY")}
    env.update(NOTIFY_SOCKET=notify.path, WATCHDOG_USEC="200000")
    proc = subprocess.Popen(
        [*QUADVOTE, "run", "-c", str(config), *extra],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        notify.close()


@pytest.mark.realtime
def test_run_notifies_pings_and_stops_on_sigterm(tmp_path: Path) -> None:
    record = tmp_path / "rec.sqlite"
    config = write_config(tmp_path, record=str(record))
    notify = Notify(tmp_path)
    with running(config, notify) as proc:
        assert "READY=1" in notify.wait_for("READY=1")
        notify.wait_for("WATCHDOG=1")
        notify.wait_for("WATCHDOG=1")  # pinged again ~100 ms later: from the running loop
        notify.wait_for("STATUS=", timeout=5.0)
        proc.send_signal(signal.SIGTERM)
        assert "STOPPING=1" in notify.wait_for("STOPPING=1")
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "stopped:" in err
    kinds = [r.kind for r in read_events(record)]
    assert kinds[0] == "start" and kinds[-1] == "stop"


@pytest.mark.realtime
def test_run_sighup_rejects_a_bad_config_and_keeps_running(tmp_path: Path) -> None:
    config = write_config(tmp_path, record=str(tmp_path / "rec.sqlite"))
    notify = Notify(tmp_path)
    with running(config, notify) as proc:
        notify.wait_for("READY=1")
        good = config.read_text()
        config.write_text(good.replace("rate_hz: 100", "rate_hz: fast"))
        proc.send_signal(signal.SIGHUP)
        notify.wait_for("RELOADING=1")
        notify.wait_for("READY=1")  # back to running, on the old config
        notify.wait_for("WATCHDOG=1")
        assert proc.poll() is None
        config.write_text(good.replace("timeout_s: 0.25", "timeout_s: 0.3"))
        proc.send_signal(signal.SIGHUP)
        notify.wait_for("RELOADING=1")
        notify.wait_for("READY=1")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    rejected = [line for line in err.splitlines() if "reload rejected" in line]
    assert len(rejected) == 1 and "rate_hz" in rejected[0]
    assert "reloaded" in err
    rows = read_events(tmp_path / "rec.sqlite")
    assert [r.kind for r in rows if r.kind in ("reload", "reload_rejected")] == [
        "reload_rejected",
        "reload",
    ]


def test_config_warnings_are_logged_once_not_on_every_reload(tmp_path: Path) -> None:
    config = write_config(tmp_path)  # its sensor timeouts are long: one warning per sensor
    notify = Notify(tmp_path)
    with running(config, notify) as proc:
        notify.wait_for("READY=1")
        for _ in range(2):
            proc.send_signal(signal.SIGHUP)
            notify.wait_for("RELOADING=1")
            notify.wait_for("READY=1")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert err.count("reloaded") == 2
    warnings = [line.split(" ", 1)[1] for line in err.splitlines() if "timeout_s:" in line]
    assert len(warnings) == 4, err
    assert len(warnings) == len(set(warnings)), "a warning repeated by a reload"


def _reset(config: Path, *extra: str) -> tuple[int, subprocess.CompletedProcess[str]]:
    """``quadvote reset -c config``: its pid (the source the record names) and its result."""
    proc = subprocess.Popen(
        [*QUADVOTE, "reset", "-c", str(config), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, err = proc.communicate(timeout=60)
    return proc.pid, subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.mark.realtime
def test_quadvote_reset_reaches_a_running_daemon(tmp_path: Path) -> None:
    """The command against a real daemon: its socket (mode 0660, beside the record), the
    decision it answers, the rows it leaves, the socket gone after the stop."""
    import pwd
    import stat

    record = tmp_path / "rec.sqlite"
    config = write_config(tmp_path, record=str(record), reset_policy={"min_interval_s": 3600})
    sock = tmp_path / "rec.reset.sock"
    notify = Notify(tmp_path)
    with running(config, notify) as proc:
        notify.wait_for("READY=1")
        assert stat.S_IMODE(os.stat(sock).st_mode) == 0o660
        pid1, first = _reset(config)
        pid2, second = _reset(config, "--variable", "AOA")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert (first.returncode, first.stdout, first.stderr) == (0, "AOA: applied\n", "")
    assert second.returncode == 1
    reason = "rate limit: the previous Reset was "
    assert second.stdout.startswith(f"AOA: refused: {reason}"), second.stdout
    assert proc.returncode == 0, err
    assert f"local Reset on {sock}" in err
    assert not sock.exists()
    me = f"local:uid={os.getuid()}({pwd.getpwuid(os.getuid()).pw_name})"
    rows = [(r.state, r.detail) for r in read_events(record) if r.kind == "reset"]
    assert rows[0] == ("applied", f"{me},pid={pid1}")
    assert rows[1][0] == "refused" and rows[1][1].startswith(f"{me},pid={pid2}: {reason}")
    assert len(rows) == 2


@pytest.mark.realtime
def test_fault_record_survives_a_restart(tmp_path: Path) -> None:
    record = tmp_path / "rec.sqlite"
    config = write_config(tmp_path, record=str(record))
    for _ in range(2):  # no sensors on the bus: every signal is declared flagged, each run
        out = subprocess.run(
            [*QUADVOTE, "run", "-c", str(config), "--duration", "0.3"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr
    rows = read_events(record)
    assert [r.kind for r in rows].count("start") == 2
    assert [r.kind for r in rows].count("stop") == 2
    flagged = [r for r in rows if r.kind == "flagged" and r.state == "declared"]
    assert len(flagged) == 8  # 4 signals x 2 runs: the first run's faults are still there
    listed = subprocess.run(
        [*QUADVOTE, "faults", "--db", str(record)], capture_output=True, text=True, timeout=60
    )
    assert listed.returncode == 0 and listed.stdout.count("flagged") == 8


@pytest.mark.realtime
def test_run_bad_input_is_one_line_error(tmp_path: Path) -> None:
    out = subprocess.run(
        [*QUADVOTE, "run", "-c", str(tmp_path / "missing.yaml")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and out.stderr.startswith("error: ")
    assert len(out.stderr.strip().splitlines()) == 1
    config = write_config(tmp_path)
    out = subprocess.run(
        [*QUADVOTE, "run", "-c", str(config), "--interface", "socketcan", "--channel", "qvno0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("error: cannot open socketcan channel qvno0")
    assert "ip link add dev qvno0 type vcan" in last


@pytest.mark.realtime
def test_run_logs_for_journald_without_timestamps(tmp_path: Path) -> None:
    config = write_config(tmp_path)
    env = dict(os.environ, JOURNAL_STREAM="8:12345")
    out = subprocess.run(
        [*QUADVOTE, "run", "-c", str(config), "--duration", "0.1", "--mode", "frame"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stderr.strip().splitlines()
    assert lines and all(re.match(r"<[0-7]>[\w.]+: ", line) for line in lines)
    running = [line for line in lines if "frame mode" in line]
    assert running and running[0].startswith("<6>")  # info
    assert any(line.startswith("<4>") and "timeout" in line for line in lines)  # a warning


def test_record_path_under_systemd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from gateway.files.config import load_config
    from gateway.files.record import record_path

    beside = load_config(write_config(tmp_path, record="bench.db"))
    elsewhere = load_config(write_config(tmp_path, name="b.yaml", record="/var/tmp/x.sqlite"))
    none = load_config(write_config(tmp_path, name="bench.yaml"))
    monkeypatch.delenv("STATE_DIRECTORY", raising=False)
    assert record_path(beside) == tmp_path / "bench.db"
    assert record_path(none) is None
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/quadvote")
    assert record_path(beside) == Path("/var/lib/quadvote/bench.db")
    assert record_path(elsewhere) == Path("/var/tmp/x.sqlite")
    assert record_path(none) == Path("/var/lib/quadvote/bench.sqlite")
