"""``quadvote play``: drift-free pacing (virtual clock), loops, an interface that goes away.

Behaviour runs on a virtual clock (the pacer's clock and sleep are injected); the one
test on the wall clock carries the ``realtime`` marker and asserts bounds a loaded
machine still meets.
"""

from __future__ import annotations

import math
import threading
import time
import uuid

import can
import pytest
from kit import BENCH_YAML

from gateway.canbus.bus import GatewayBus
from gateway.cli import main
from gateway.files.config import BusConfig
from gateway.files.logs import read_logs
from gateway.tools.play import Pacer, Player, loop_gap, timeline


class VirtualClock:
    """A clock that only moves when slept on (plus an optional cost per read)."""

    def __init__(self, start: float = 100.0) -> None:
        self.now = start
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += s


def channel() -> str:
    return f"qv-play-{uuid.uuid4().hex[:8]}"


def frames(n: int, period: float = 0.01, t0: float = 50.0):
    return [
        (
            can.Message(arbitration_id=0x100 + k % 2, is_extended_id=False, data=[k % 256]),
            t0 + k * period,
        )
        for k in range(n)
    ]


def test_pacer_deadlines_come_from_the_origin_not_the_previous_frame():
    clock = VirtualClock()
    pacer = Pacer(2.0, clock=clock, sleep=clock.sleep)
    assert pacer.wait(10.0) == 0.0
    clock.now += 0.3  # the machine stalls for 300 ms of wall time
    late = pacer.wait(10.1)  # due at 100.05: sent late, counted by the caller
    assert late == pytest.approx(0.25)
    pacer.wait(11.0)  # due at 100.5 exactly: the stall is not carried on
    assert clock.now == pytest.approx(100.5)


def test_pacer_max_gap_shortens_pauses():
    clock = VirtualClock()
    pacer = Pacer(1.0, max_gap=1.0, clock=clock, sleep=clock.sleep)
    for t in (0.0, 0.5, 60.5, 61.0):
        pacer.wait(t)
    assert clock.now == pytest.approx(100.0 + 2.0) and pacer.skipped == pytest.approx(59.0)


def test_timeline_loops_on_the_logs_own_grid():
    log = frames(10)
    first, last, gap = loop_gap(log)
    assert (first, last) == (50.0, pytest.approx(50.09)) and gap == pytest.approx(0.02)
    got = list(timeline(lambda: iter(log), loops=3))
    assert len(got) == 30 and [k for *_, k in got[9:11]] == [0, 1]
    assert got[10][1] == pytest.approx(50.09 + 0.02)
    ts = [t for _, t, _ in got]
    assert ts == sorted(ts)


def test_player_sends_every_frame_at_its_time_on_the_virtual_bus():
    ch = channel()
    clock = VirtualClock()
    bus = GatewayBus.open(BusConfig("virtual", ch), clock=clock)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        stats = Player(bus, Pacer(1.0, clock=clock, sleep=clock.sleep)).play(
            timeline(lambda: iter(frames(50)), 2)
        )
        got = []
        while (m := rx.recv(0)) is not None:
            got.append(m)
    finally:
        bus.shutdown()
        rx.shutdown()
    assert stats.sent == 100 and stats.dropped == 0 and stats.loops == 2 and stats.late == 0
    assert [m.data[0] for m in got] == [k % 256 for k in range(50)] * 2
    assert clock.now == pytest.approx(100.0 + 0.49 + 0.02 + 0.49)


def test_player_survives_the_interface_going_down_and_back():
    """The bus is shut down under the player at frame 20 (as an interface that goes away) and
    the opener refuses for a while; the player drops what falls due meanwhile and goes on."""
    ch = channel()
    clock = VirtualClock()
    state = {"down_until": -math.inf, "opens": 0}

    def opener() -> can.BusABC:
        state["opens"] += 1
        if clock() < state["down_until"]:
            raise can.CanOperationError("No such device")
        return can.Bus(interface="virtual", channel=ch, receive_own_messages=False)

    bus = GatewayBus(opener, name=f"virtual:{ch}", clock=clock)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    got = []

    def sent(msg: can.Message, t: float) -> None:
        if msg.data[0] == 19:  # take the interface away for 0.5 s of play time
            state["down_until"] = clock() + 0.5
            assert bus.bus is not None
            bus.bus.shutdown()

    try:
        stats = Player(bus, Pacer(1.0, clock=clock, sleep=clock.sleep), on_sent=sent).play(
            timeline(lambda: iter(frames(200)), 1)
        )
        while (m := rx.recv(0)) is not None:
            got.append(m.data[0])
    finally:
        bus.shutdown()
        rx.shutdown()
    assert stats.frames == 200 and stats.sent + stats.dropped == 200
    assert 40 <= stats.dropped <= 80  # 0.5 s of 100 Hz frames, plus the reconnect backoff
    assert got[:20] == list(range(20)) and got[-1] == 199
    assert bus.stats.disconnects == 1 and bus.stats.reconnects == 1


def test_error_frames_are_counted_not_sent():
    ch = channel()
    clock = VirtualClock()
    bus = GatewayBus.open(BusConfig("virtual", ch), clock=clock)
    log = [*frames(3), (can.Message(is_error_frame=True, arbitration_id=0x40), 50.05)]
    try:
        stats = Player(bus, Pacer(1.0, clock=clock, sleep=clock.sleep)).play(
            timeline(lambda: iter(log), 1)
        )
    finally:
        bus.shutdown()
    assert stats.sent == 3 and stats.error_frames == 1


@pytest.mark.realtime
def test_play_cli_paces_a_simulated_log_in_real_time(tmp_path, capsys):
    """Wall clock: 2.5 s of a scenario at 4x speed take about 0.6 s; bounds a loaded
    machine meets (no frame lost, the span within 0.4..3 s)."""
    log = tmp_path / "spike.log"
    scenario = tmp_path / "short.yaml"
    scenario.write_text(
        "duration_s: 2.5\nvariables:\n  AOA:\n    truth: {kind: constant, value: 3.0}\n"
        "    sensors: [{faults: [{kind: spike, start_s: 1, end_s: 1.05, value: 4}]}]\n"
    )
    assert main(["simulate", str(scenario), "-c", str(BENCH_YAML), "-o", str(log)]) == 0
    ch = channel()
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    got: list[float] = []
    done = threading.Event()

    def listen() -> None:
        while not done.is_set():
            m = rx.recv(0.05)
            if m is not None:
                got.append(time.monotonic())

    t = threading.Thread(target=listen, daemon=True)
    t.start()
    try:
        rc = main(["play", str(log), "--interface", "virtual", "--channel", ch, "--speed", "4"])
        time.sleep(0.2)
    finally:
        done.set()
        t.join(2)
        rx.shutdown()
    assert rc == 0
    assert len(got) == len(list(read_logs([log]))) == 1000
    assert 0.4 < got[-1] - got[0] < 3.0
    assert "1000 frames sent, 0 dropped" in capsys.readouterr().err
