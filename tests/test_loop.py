"""The live loop on python-can's virtual bus: what only a real clock can show.

What is voted, when a step is taken and what a reload keeps are tested on the
stepping core with virtual time (tests/test_stepper.py). These tests run the
loop on the wall clock, so each asserts counts and bounds that a slow, loaded
2-core machine still meets (marker ``realtime``); bench/gateway.py measures
the figures.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import signal
import socket
import sqlite3
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest
from kit import (
    Sensors,
    config_at_rate,
    decode_outputs,
    drain,
    make_rig,
    rate_dict,
    rig_from_file,
    run_in_thread,
    unique_channel,
    wait_for,
    write_config,
)

from gateway.canbus.codec import decode
from gateway.cli.run import queued_logging
from gateway.daemon.record_writer import RecordWriter
from gateway.daemon.sdnotify import SdNotify
from gateway.errors import BusError
from gateway.files.record import Record, read_events

pytestmark = pytest.mark.realtime


@pytest.mark.parametrize("mode", ["timer", "frame"])
def test_loop_cycles_and_sends_what_it_steps(mode: str) -> None:
    rig = make_rig(mode)
    monitor = rig.monitor()
    sensors = Sensors(rig)
    sensors.start()
    stats = rig.loop.run(1.0)
    sensors.stop()
    frames = rig.outputs(drain(monitor, []))
    monitor.shutdown()
    rig.bus.shutdown()
    # absolute deadlines: every deadline of the second is passed or skipped, none drifts
    assert stats.slots + stats.missed_deadlines in range(99, 102)
    assert (
        stats.steps == stats.slots >= 50 and stats.frame_steps + stats.deadline_steps == stats.steps
    )
    by_id = {rig.db.get_message_by_frame_id(f.arbitration_id).name for f in frames}
    assert by_id == {"AOA_Vote", "QV_Status"}
    for f in frames:  # every frame on the bus decodes with the DBC, exactly its length
        msg = rig.db.get_message_by_frame_id(f.arbitration_id)
        assert len(f.data) == msg.length
        decode(msg, bytes(f.data))
    outputs = decode_outputs(rig, frames)
    assert len(outputs) == stats.frames_out == stats.steps
    assert outputs[-1]["AOA_Voted"] == pytest.approx(3.1, abs=0.006)
    status = [
        decode(rig.db.get_message_by_name("QV_Status"), bytes(f.data))
        for f in frames
        if f.arbitration_id == rig.db.get_message_by_name("QV_Status").frame_id
    ]
    assert len(status) == stats.status_frames == stats.steps
    assert status[-1]["QV_Cycle"] == stats.steps % 65536
    assert status[-1]["QV_Mode"] == (1 if mode == "frame" else 0)
    # lateness is measured for every slot; a bound a loaded machine meets: two periods
    assert len(stats.lateness_s) == stats.slots and min(stats.lateness_s) >= 0.0
    assert np.median(stats.lateness_s) < 0.02
    assert len(stats.cpu_s) == stats.slots and len(stats.latency_s) > 0


def test_deadlines_are_absolute_and_overruns_are_counted() -> None:
    """A slow cycle is an overrun: the missed deadlines are skipped and counted."""
    rig = make_rig("timer")
    stalls = {20: 0.035, 40: 0.012}  # slot -> extra work (s)

    def slow(loop: object) -> None:
        extra = stalls.get(rig.loop.stats.slots)
        if extra:
            time.sleep(extra)

    rig.loop.after_slot = slow
    stats = rig.loop.run(1.0)
    assert rig.loop.started_at is not None
    elapsed = time.monotonic() - rig.loop.started_at
    rig.bus.shutdown()
    assert stats.overruns >= 2 and stats.missed_deadlines >= 4  # 3 + 1 at least
    overruns = [i for i in stats.incidents if i.kind == "overrun"]
    assert len(overruns) == stats.overruns
    assert max(i.excess_s for i in overruns) >= 0.035 - 0.01 - 0.005  # slot 20's stall
    assert stats.slots + stats.missed_deadlines in range(99, 102)  # no drift, no burst
    assert stats.longest_gap_s >= 0.035
    assert elapsed >= 1.0  # not cut short; the upper end is the machine's (its last slot)


def test_gc_frozen_while_running_and_only_then() -> None:
    """freeze_gc (on in every config by default) holds while the loop runs."""
    rig = make_rig("timer")
    assert rig.loop.settings.freeze_gc
    frozen: list[int] = []
    rig.loop.after_slot = lambda loop: frozen.append(gc.get_freeze_count())
    assert gc.get_freeze_count() == 0
    rig.loop.run(0.3)
    rig.bus.shutdown()
    assert frozen and min(frozen) > 1000  # cantools, numpy, the pipeline: permanent
    assert gc.get_freeze_count() == 0


def test_interface_lost_keeps_cycling_and_reconnects() -> None:
    channel = unique_channel()
    allow = threading.Event()
    allow.set()
    opened: list[can.BusABC] = []

    def opener() -> can.BusABC:
        if not allow.is_set():
            raise BusError(f"cannot open virtual channel {channel}: No such device")
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        opened.append(bus)
        return bus

    rig = make_rig("timer", opener=opener, channel=channel)
    loop, gw, pipeline = rig.loop, rig.bus, rig.pipeline
    monitor = rig.monitor()
    sensors = Sensors(rig)
    thread = run_in_thread(loop)
    sensors.start()
    try:
        assert wait_for(lambda: loop.stats.steps > 30)
        allow.clear()
        opened[0].shutdown()  # the interface disappears
        assert wait_for(lambda: not gw.connected)
        deadlines = loop.stats.slots + loop.stats.missed_deadlines
        time.sleep(0.6)  # the loop keeps its grid without input
        assert loop.stats.slots + loop.stats.missed_deadlines >= deadlines + 40
        drain(monitor, [])
        allow.set()
        assert wait_for(lambda: gw.connected)
        frames: list[can.Message] = []
        assert wait_for(lambda: len(decode_outputs(rig, drain(monitor, frames))) >= 10)
    finally:
        loop.request_stop()
        thread.join(10.0)
        sensors.stop()
        monitor.shutdown()
        gw.shutdown()
    assert gw.stats.disconnects == 1 and gw.stats.reconnects == 1
    assert gw.stats.reconnect_failures >= 1
    outputs = decode_outputs(rig, frames)
    # the outage starved every sensor (every lane timed out, longer than the voter's
    # re-acquisition time): the voter restarts as at power-on in the first cycle a lane
    # is heard again and votes the lanes heard at once, instead of holding quality 0
    # for the healing time (10 s) as before R-D-21
    assert pipeline.stats.timeouts > 0
    assert outputs[-1]["AOA_Quality"] > 0, outputs


def test_sighup_reloads_and_a_bad_config_keeps_the_running_one(
    tmp_path: Path, restore_signals: None
) -> None:
    """The signal path: SIGHUP -> a helper thread reads the file -> swapped after a step.
    (What a reload keeps is tested on virtual time in test_stepper.py.)"""
    path = write_config(tmp_path)
    rig = rig_from_file(path, "timer")
    rig.loop.install_signal_handlers()
    thread = run_in_thread(rig.loop)
    try:
        text = path.read_text()
        path.write_text(text.replace("timeout_s: 0.25", "timeout_s: 0.3"))
        old = rig.loop.pipeline
        os.kill(os.getpid(), signal.SIGHUP)
        assert wait_for(lambda: rig.loop.stats.reloads == 1)
        assert rig.loop.pipeline is not old
        assert rig.loop.pipeline.config.variables[0].sensors[1].timeout_s == 0.3
        path.write_text(text.replace("rate_hz: 100", "rate_hz: -5"))
        current = rig.loop.pipeline
        os.kill(os.getpid(), signal.SIGHUP)
        assert wait_for(lambda: rig.loop.stats.reload_errors == 1)
        assert rig.loop.pipeline is current
        steps = rig.loop.stats.steps
        assert wait_for(lambda: rig.loop.stats.steps > steps + 10)
        os.kill(os.getpid(), signal.SIGTERM)  # stop after the current cycle
        thread.join(10.0)
        assert not thread.is_alive()
    finally:
        rig.loop.request_stop()
        thread.join(10.0)
        rig.bus.shutdown()


def test_watchdog_pings_from_the_loop_and_stops_when_it_stalls(tmp_path: Path) -> None:
    sock_path = str(tmp_path / "notify.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(sock_path)
    notifier = SdNotify(env={"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "100000"})
    stall = threading.Event()
    stalled = threading.Event()
    release = threading.Event()

    def hook(loop: object) -> None:
        if stall.is_set():
            stalled.set()
            release.wait(10.0)  # the loop hangs here, as a stuck cycle would

    rig = make_rig("timer", notifier=notifier, after_slot=hook)
    thread = run_in_thread(rig.loop)

    def pings(window: float, enough: int | None = None) -> int:
        """Pings received within ``window`` s (or until ``enough`` came)."""
        listener.settimeout(0.01)
        n = 0
        end = time.monotonic() + window
        while time.monotonic() < end and (enough is None or n < enough):
            try:
                if listener.recv(4096) == b"WATCHDOG=1":
                    n += 1
            except TimeoutError:
                pass
        return n

    try:
        # every 50 ms (half of 100 ms): 5 within 0.25 s on a quiet machine; a loaded one
        # may take longer, the bound is only from below
        assert pings(10.0, enough=5) == 5
        stall.set()
        assert stalled.wait(10.0)  # the loop is stuck in its cycle from here on
        pings(0.06)  # a ping sent before it got stuck may still be queued
        assert pings(0.6) == 0  # a stalled loop stops pinging: systemd would restart it
        stall.clear()
        release.set()
        assert pings(10.0, enough=5) == 5  # and pings again once it cycles
    finally:
        rig.loop.request_stop()
        release.set()
        thread.join(10.0)
        rig.bus.shutdown()
        listener.close()
    assert rig.loop.stats.overruns >= 1  # the stall is an overrun, counted
    assert math.isfinite(rig.loop.stats.max_lateness_s)


def test_stop_summary_says_skipped_deadlines_gaps_and_time_below_quality_4() -> None:
    rig = make_rig("timer")  # no sensors: quality 0 from the first step
    rig.loop.run(0.5)
    rig.bus.shutdown()
    text = rig.loop.summary_text()
    assert "skipped deadlines" in text and "longest gap between steps" in text
    below = rig.loop.stepper.quality_below_4_s()["AOA"]
    assert 0.3 <= below <= 0.5 and f"quality below 4: AOA {below:.2f} s" in text


def test_the_loop_thread_writes_no_record_row_and_no_log_line(tmp_path: Path) -> None:
    """Every record write happens in the writer's thread, every log line in the logging
    listener's: the loop thread only queues them."""
    record_threads: list[str] = []
    log_threads: list[str] = []

    class Watched(Record):
        def append(self, events, wall=None):  # type: ignore[no-untyped-def]
            record_threads.append(threading.current_thread().name)
            super().append(events, wall)

        def log(self, kind, detail="", t=None, variable=None):  # type: ignore[no-untyped-def]
            record_threads.append(threading.current_thread().name)
            super().log(kind, detail, t, variable)

    class Handler(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            log_threads.append(threading.current_thread().name)

    listener = queued_logging(Handler(), logging.DEBUG)
    try:
        path = tmp_path / "rec.sqlite"
        writer = RecordWriter(path, opener=lambda: Watched(path))
        rig = make_rig("timer", record=writer)  # no sensors: faults declared, recorded
        rig.loop.request_reload()  # no reloader: the loop thread logs a warning
        thread = threading.Thread(target=rig.loop.run, args=(0.3,), name="loop-under-test")
        thread.start()
        thread.join(30.0)
        rig.bus.shutdown()
        writer.close()
    finally:
        listener.stop()
        logging.getLogger().handlers.clear()
    assert record_threads and set(record_threads) == {"quadvote-record"}
    assert log_threads and "loop-under-test" not in log_threads
    kinds = [r.kind for r in read_events(tmp_path / "rec.sqlite")]
    assert kinds[0] == "start" and kinds[-1] == "stop" and "flagged" in kinds


def test_a_locked_record_stops_no_cycle(tmp_path: Path) -> None:
    """The record held under an exclusive lock for 10 s (as a sqlite3 shell or a backup
    would) while the loop votes and reloads: no deadline is missed, nothing is lost.

    Before the writer thread, the loop waited out SQLite's 5 s busy timeout inside a
    slot at every blocked write: at 5 Hz, 25 deadlines skipped at once. The loop runs
    as the daemon runs with ``realtime.priority`` (SCHED_FIFO, where the system allows
    it, as it does for root in CI): then the machine's other work cannot keep it
    waiting, and no deadline may be missed. Without the priority, at a load average
    of 10 on this 2-core machine, the scheduler alone was seen to hold the loop thread
    0.4 s in one slot; so there the bound is what such a machine meets (at most two
    deadlines of 200 ms skipped, no gap of a second), which a blocking write misses
    fivefold.
    """
    path = tmp_path / "rec.sqlite"
    writer = RecordWriter(path)
    config = write_config(tmp_path, rate_dict(5.0, timeout_cycles=2))
    rig = rig_from_file(config, "timer", record=writer)
    lock = sqlite3.connect(str(path), isolation_level=None)
    lock.execute("BEGIN EXCLUSIVE")
    fifo: list[bool] = []

    def run_at_priority() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))  # this thread only
            fifo.append(True)
        except (AttributeError, OSError):
            fifo.append(False)
        rig.loop.run()

    thread = threading.Thread(target=run_at_priority, name="test-loop", daemon=True)
    thread.start()  # no sensors: validities lost, faults declared: rows
    assert rig.loop.running.wait(30.0)
    try:
        time.sleep(5.0)
        rig.loop.request_reload()  # the reload row waits in the queue with the others
        assert wait_for(lambda: rig.loop.stats.reloads == 1)
        assert writer.stats.written == 0 and writer.backlog > 0  # the lock holds them
        time.sleep(max(0.0, 10.0 - (time.monotonic() - rig.loop.started_at)))
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    time.sleep(0.5)
    rig.loop.request_stop()
    thread.join(10.0)
    rig.bus.shutdown()
    writer.close()
    stats = rig.loop.stats
    if fifo[0]:
        assert stats.missed_deadlines == 0 and stats.overruns == 0
    else:
        assert stats.missed_deadlines <= 2
    assert stats.steps == stats.slots >= 48 and stats.longest_gap_s < 1.0
    assert writer.stats.retries >= 1 and writer.stats.dropped == 0 and writer.stats.errors == 0
    rows = read_events(path)
    kinds = [r.kind for r in rows]
    assert kinds[0] == "start" and kinds[-1] == "stop" and kinds.count("reload") == 1
    assert kinds.count("flagged") == 4 and kinds.count("valid") == 4
    assert writer.stats.written == writer.stats.entries


def test_a_rate_the_machine_cannot_hold_is_warned_about_after_a_second(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """10 kHz: a step alone takes about 0.1 ms here, so most deadlines are skipped."""
    rig = make_rig("timer", config_at_rate(10_000.0, timeout_cycles=300))
    with caplog.at_level(logging.WARNING, logger="gateway.daemon.loop"):
        rig.loop.run(1.5)
    rig.bus.shutdown()
    warned = [r.getMessage() for r in caplog.records if "more than this machine holds" in r.message]
    assert len(warned) == 1 and warned[0].startswith("rate_hz 10000 is more than")
    assert "deadlines were skipped" in warned[0]
    assert rig.loop.stats.missed_deadlines > 0.1 * (
        rig.loop.stats.slots + rig.loop.stats.missed_deadlines
    )
