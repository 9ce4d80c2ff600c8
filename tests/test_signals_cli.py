"""SIGTERM and SIGINT on the commands that write or pace (issue 20): a replay or a sweep
stopped by either leaves no hidden ``.tmp`` file and no ``.sweep-parts.*`` directory,
and ``quadvote play`` stops within a slice of its sleep even in an hour-long pause of
the log or at ``--speed 1e-9``. Each command runs in a subprocess; every wait is bounded."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from kit import BENCH_YAML
from kit.sims import simulate, steady, write_grid

from gateway.tools.play import WAKE_S, Pacer

#: a scenario long enough that its replay and its sweep are still running when signalled
LONG = steady(150)
#: the longest any command may take to start, or to end once signalled (a loaded machine)
WAIT_S = 60.0


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(tmp_path_factory.mktemp("long"), "long", LONG, fmt="log")


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gateway", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _until(what: Callable[[], bool], proc: subprocess.Popen[str]) -> None:
    end = time.monotonic() + WAIT_S
    while not what():
        if proc.poll() is not None:
            pytest.fail(f"ended (status {proc.returncode}) before: {proc.stderr.read()}")  # type: ignore[union-attr]
        if time.monotonic() > end:
            proc.kill()
            pytest.fail("not seen within the wait")
        time.sleep(0.005)


def _stop(proc: subprocess.Popen[str], signum: int) -> tuple[int, str, float]:
    """Send ``signum``; (exit status, stderr, seconds from the signal to the exit)."""
    t0 = time.monotonic()
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"still running {WAIT_S:g} s after signal {signum}")
    return proc.returncode, err, time.monotonic() - t0


def _hidden(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.startswith("."))


def _handles_sigterm(proc: subprocess.Popen[str]) -> bool:
    """Has the process installed its SIGTERM handler (the SigCgt mask of /proc)?"""
    try:
        status = Path(f"/proc/{proc.pid}/status").read_text()
    except OSError:
        return False
    caught = next(line for line in status.splitlines() if line.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) >> (signal.SIGTERM - 1) & 1)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_replay_stopped_leaves_no_temporary_file(
    long_log: Path, tmp_path: Path, signum: int
) -> None:
    """Probe: SIGTERM during a replay left its hidden .tmp files (SIGINT left nothing)."""
    out = tmp_path / "out"
    out.mkdir()
    proc = _start("replay", str(long_log), "-c", str(BENCH_YAML), "-o", str(out))
    _until(lambda: any(n.endswith(".tmp") for n in _hidden(out)), proc)
    rc, err, _ = _stop(proc, signum)
    assert (rc, err) == (
        (143, "error: terminated\n") if signum == signal.SIGTERM else (130, "error: interrupted\n")
    )
    assert list(out.iterdir()) == []  # no output half-written, no temporary file


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sweep_stopped_leaves_no_parts_directory(
    long_log: Path, tmp_path: Path, signum: int
) -> None:
    """Probe: SIGTERM during a sweep left its .sweep-parts.* directory."""
    grid = write_grid(
        tmp_path, {"variable": "AOA", "product": {"miscompare.persistent_on": [1.2, 2.0]}}
    )
    out = tmp_path / "out"
    out.mkdir()
    proc = _start(
        "sweep", str(long_log), "-c", str(BENCH_YAML), "--grid", str(grid), "-o", str(out)
    )
    _until(lambda: any(n.startswith(".sweep-parts.") for n in _hidden(out)), proc)
    rc, err, _ = _stop(proc, signum)
    assert rc == (143 if signum == signal.SIGTERM else 130), err
    assert "Traceback" not in err
    assert list(out.iterdir()) == []


def _wait_until_stopped(speed: float, t: float) -> float:
    """The virtual time a wait for log time ``t`` lasts when Ctrl-C comes 0.5 s into it."""
    now = [0.0]
    stop = [False]

    def sleep(s: float) -> None:
        assert 0 < s <= WAKE_S
        now[0] += s
        stop[0] = now[0] >= 5 * WAKE_S

    pacer = Pacer(speed, clock=lambda: now[0], sleep=sleep)
    pacer.wait(0.0)
    pacer.wait(t, lambda: stop[0])
    return now[0]


def test_pacer_sees_a_stop_within_one_slice() -> None:
    """Virtual time: a frame due in an hour (or at --speed 1e-9) is waited for in slices of
    WAKE_S, and a stop asked during the wait ends it after the slice in progress."""
    assert _wait_until_stopped(1.0, 3600.0) == pytest.approx(5 * WAKE_S)
    assert _wait_until_stopped(1e-9, 1.0) == pytest.approx(5 * WAKE_S)
    # without a stop, the slices end exactly at the deadline: no drift
    now = [0.0]
    pacer = Pacer(1.0, clock=lambda: now[0], sleep=lambda s: now.__setitem__(0, now[0] + s))
    pacer.wait(0.0)
    assert pacer.wait(2.35) == 0.0 and now[0] == pytest.approx(2.35)


@pytest.mark.realtime
@pytest.mark.parametrize(
    ("signum", "gap", "speed"),
    [(signal.SIGINT, 3600.0, "1"), (signal.SIGTERM, 3600.0, "1"), (signal.SIGTERM, 0.01, "1e-9")],
)
def test_play_stops_in_a_long_pause(tmp_path: Path, signum: int, gap: float, speed: str) -> None:
    """Probe: `quadvote play` with a 1-hour gap in the log, or with --speed 1e-9, ignored
    SIGINT and SIGTERM for more than 30 s. Wall clock: it ends within 1 s of the signal
    (the sleep is cut in slices of 0.1 s; the bound leaves a loaded machine 3 s)."""
    log = tmp_path / "gap.log"
    log.write_text(
        f"(100.000000) can0 101#00\n(100.001000) can0 101#01\n({100 + gap:.6f}) can0 101#02\n"
    )
    proc = _start(
        "play",
        str(log),
        "--interface",
        "virtual",
        "--channel",
        f"qv-{os.getpid()}",
        "--speed",
        speed,
    )
    _until(lambda: _handles_sigterm(proc), proc)
    time.sleep(1.5)  # into the pause: the log is read and the bus opened
    rc, err, took = _stop(proc, signum)
    assert rc in (0, 128 + signal.SIGTERM, 130), err
    assert "Traceback" not in err
    assert took < 3.0, f"{took:.2f} s from the signal to the exit"
