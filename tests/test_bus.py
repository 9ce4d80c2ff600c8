"""gateway.canbus.bus over python-can's virtual interface (no mocks)."""

from __future__ import annotations

import threading
import time
import uuid

import can
import pytest

from gateway.canbus.bus import GatewayBus, bus_kwargs, is_gone, link_is_up, open_bus
from gateway.errors import BusError
from gateway.files.config import BusConfig


def channel() -> str:
    return f"test-bus-{uuid.uuid4().hex[:8]}"


def sink(out: list[tuple[can.Message, float]]):  # type: ignore[no-untyped-def]
    return lambda msg, t: out.append((msg, t))


def vbus(ch: str, **kw: object) -> can.BusABC:
    return can.Bus(interface="virtual", channel=ch, receive_own_messages=False, **kw)


def test_kwargs_are_explicit() -> None:
    socketcan = BusConfig("socketcan", "vcan0", fd=True, bitrate=500_000)
    kw = bus_kwargs(socketcan, [{"can_id": 1, "can_mask": 0x7FF}])
    assert kw["interface"] == "socketcan" and kw["channel"] == "vcan0"
    assert kw["receive_own_messages"] is False and kw["fd"] is True
    assert kw["can_filters"] == [{"can_id": 1, "can_mask": 0x7FF}]
    assert kw["bitrate"] == 500_000
    assert bus_kwargs(BusConfig("virtual", "x", fd=True))["protocol"] is can.CanProtocol.CAN_FD
    assert "bitrate" not in bus_kwargs(BusConfig("virtual", "x"))


def test_open_missing_socketcan_is_one_line_with_vcan_commands() -> None:
    with pytest.raises(BusError) as info:
        open_bus(BusConfig("socketcan", "qvnosuch0"))
    text = str(info.value)
    assert "\n" not in text
    assert "socketcan channel qvnosuch0" in text
    assert "modprobe vcan; ip link add dev qvnosuch0 type vcan; ip link set up qvnosuch0" in text


def test_open_unknown_interface() -> None:
    with pytest.raises(BusError, match="cannot open nonesuch channel x"):
        open_bus(BusConfig("nonesuch", "x"))


def test_wait_returns_at_deadline_without_frames() -> None:
    gw = GatewayBus.open(BusConfig("virtual", channel()))
    t0 = time.monotonic()
    out: list[tuple[can.Message, float]] = []
    assert gw.wait(t0 + 0.05, sink(out)) == 0
    assert out == []
    assert 0.04 <= time.monotonic() - t0 < 1.0
    gw.shutdown()


def test_wait_wakes_on_frame_and_drains_all() -> None:
    ch = channel()
    gw = GatewayBus.open(BusConfig("virtual", ch))
    tx = vbus(ch)
    for i in range(5):
        tx.send(can.Message(arbitration_id=0x100 + i, data=[i], is_extended_id=False))
    out: list[tuple[can.Message, float]] = []
    t0 = time.monotonic()
    assert gw.wait(t0 + 5.0, sink(out)) == 5
    assert time.monotonic() - t0 < 1.0
    assert [m.arbitration_id for m, _ in out] == [0x100, 0x101, 0x102, 0x103, 0x104]
    assert all(t0 <= t <= time.monotonic() for _, t in out)
    assert gw.stats.received == 5
    tx.shutdown()
    gw.shutdown()


def assert_only_0x200_passes(gw: GatewayBus, ch: str) -> None:
    """Frames 0x100 and 0x200 sent on ``ch``: the gateway (filtered to 0x200) gets 0x200 only."""
    tx = vbus(ch)
    tx.send(can.Message(arbitration_id=0x100, data=[1], is_extended_id=False))
    tx.send(can.Message(arbitration_id=0x200, data=[2], is_extended_id=False))
    out: list[tuple[can.Message, float]] = []
    deadline = time.monotonic() + 0.2
    while time.monotonic() < deadline:
        gw.wait(deadline, sink(out))
    assert [m.arbitration_id for m, _ in out] == [0x200]
    tx.shutdown()
    gw.shutdown()


def test_filters_apply() -> None:
    ch = channel()
    gw = GatewayBus.open(BusConfig("virtual", ch), [{"can_id": 0x200, "can_mask": 0x7FF}])
    assert_only_0x200_passes(gw, ch)


def test_send_retries_then_drops_on_full_queue_without_raising() -> None:
    ch = channel()
    gw = GatewayBus.open(BusConfig("virtual", ch))
    rx = vbus(ch, rx_queue_size=1)  # a receiver whose queue fills at once
    msg = can.Message(arbitration_id=0x300, data=[0], is_extended_id=False)
    assert gw.send(msg, time.monotonic() + 0.01) is True
    t0 = time.monotonic()
    assert gw.send(msg, t0 + 0.01) is False  # full: retried within the budget, dropped
    assert time.monotonic() - t0 < 0.5
    assert gw.stats.send_dropped == 1 and gw.stats.send_retries >= 1
    assert rx.recv(0) is not None
    assert gw.send(msg, time.monotonic() + 0.01) is True
    assert gw.stats.sent == 2
    rx.shutdown()
    gw.shutdown()


def test_send_retry_succeeds_when_queue_drains_within_budget() -> None:
    ch = channel()
    gw = GatewayBus.open(BusConfig("virtual", ch))
    rx = vbus(ch, rx_queue_size=1)
    msg = can.Message(arbitration_id=0x300, data=[0], is_extended_id=False)
    gw.send(msg, time.monotonic())
    timer = threading.Timer(0.02, lambda: rx.recv(0))
    timer.start()
    assert gw.send(msg, time.monotonic() + 2.0) is True
    timer.join()
    assert gw.stats.send_retries >= 1 and gw.stats.send_dropped == 0
    rx.shutdown()
    gw.shutdown()


class Link:
    """A virtual interface that can go away and come back, opened by a GatewayBus.

    ``up`` is the link state a ``link_check`` reports; ``openable`` is whether a
    reopen succeeds (a SocketCAN bind on a down interface succeeds: ``openable``
    without ``up`` is that case, and the reopened bus then fails at once).
    """

    def __init__(self) -> None:
        self.ch = channel()
        self.up = True
        self.openable = True
        self.opened: list[can.BusABC] = []

    def opener(self) -> can.BusABC:
        if not self.openable:
            raise BusError(f"cannot open virtual channel {self.ch}: No such device")
        bus = vbus(self.ch)
        if not self.up:
            bus.shutdown()  # bound, but the first receive or send fails
        self.opened.append(bus)
        return bus

    def down(self) -> None:
        self.up = False
        self.opened[-1].shutdown()


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def msg(i: int = 1) -> can.Message:
    return can.Message(arbitration_id=i, data=[i & 0xFF], is_extended_id=False)


def test_an_outage_is_one_disconnect_however_often_the_reopen_fails_again() -> None:
    # no link check (like udp_multicast): a reopened bus is on probation until a
    # frame goes out; a bind that succeeds on a down link fails at the next send,
    # and that is the same outage, not a new lost/restored pair
    link = Link()
    clock = FakeClock()
    gw = GatewayBus(link.opener, name="test", clock=clock, resume_s=0.5)
    link.down()
    out: list[tuple[can.Message, float]] = []
    gw.wait(clock.t, sink(out))
    assert not gw.connected and gw.stats.disconnects == 1
    assert gw.send(msg(), clock.t) is False  # dropped while down, no exception
    for _ in range(5):  # the reopen binds, the send fails: still the same outage
        clock.t += 0.25
        assert gw.maybe_reconnect() is True  # open, on probation
        assert not gw.connected
        assert gw.send(msg(), clock.t) is False
        assert not gw.connected
    assert gw.stats.disconnects == 1 and gw.stats.reconnects == 0
    assert gw.stats.reconnect_failures == 5
    link.up = True
    clock.t += 0.25
    assert gw.maybe_reconnect() is True and not gw.connected  # reopened, on probation
    rx = vbus(link.ch)
    assert gw.send(msg(7), clock.t) is True  # the frame went out: the outage is over
    assert gw.connected and gw.stats.disconnects == 1 and gw.stats.reconnects == 1
    assert rx.recv(1.0).arbitration_id == 7
    gw.shutdown()
    assert not gw.maybe_reconnect()  # closed on purpose: never reopened
    rx.shutdown()


def test_a_down_link_is_not_reopened_and_resumes_within_the_bound() -> None:
    link = Link()
    clock = FakeClock()
    gw = GatewayBus(link.opener, name="test", clock=clock, resume_s=0.4, link_check=lambda: link.up)
    link.down()
    link.openable = True  # the kernel would accept the bind: the link check must refuse
    gw.wait(clock.t, sink([]))
    assert not gw.connected
    opened = len(link.opened)
    for _ in range(40):  # 4 s down, looked at every cycle of a 10 Hz loop
        clock.t += 0.1
        assert gw.maybe_reconnect(clock.t) is False
    assert len(link.opened) == opened, "a down link must not be reopened"
    assert gw.stats.link_down_polls == 40  # the link state asked on every cycle
    link.up = True
    up_at = clock.t
    while not gw.maybe_reconnect(clock.t):
        clock.t += 0.1
    assert clock.t - up_at <= 0.1  # at the first look after the link came up
    assert gw.stats.disconnects == 1 and gw.stats.reconnects == 1
    assert gw.stats.reconnect_failures == 0
    gw.shutdown()


def test_filters_set_during_an_outage_apply_to_the_reopened_bus() -> None:
    link = Link()
    gw = GatewayBus(link.opener, name="test", link_check=lambda: link.up, resume_s=0.01)
    link.down()
    gw.wait(time.monotonic(), sink([]))
    gw.set_filters([{"can_id": 0x200, "can_mask": 0x7FF}])
    link.up = True
    time.sleep(0.01)
    assert gw.maybe_reconnect()
    assert_only_0x200_passes(gw, link.ch)


def test_resume_bound_must_be_positive() -> None:
    with pytest.raises(ValueError, match="resume_s"):
        GatewayBus(lambda: vbus(channel()), resume_s=0.0)


def test_drain_stops_at_its_deadline_and_shed_drops_the_rest() -> None:
    ch = channel()
    clock = FakeClock()
    gw = GatewayBus(lambda: vbus(ch), name="test", clock=clock)
    tx = vbus(ch)
    for i in range(10):
        tx.send(msg(0x100 + i))
    time.sleep(0.05)
    seen: list[int] = []

    def slow_sink(m: can.Message, t: float) -> None:
        seen.append(m.arbitration_id)
        clock.t += 0.001  # each frame costs a millisecond of the slot

    assert gw.drain(slow_sink, until=clock.t + 0.0035) == 4
    assert seen == [0x100, 0x101, 0x102, 0x103]
    gw.shutdown()
    tx.shutdown()


def test_shed_drops_stale_frames_and_keeps_the_first_fresh_one() -> None:
    ch = channel()
    gw = GatewayBus(lambda: vbus(ch), name="test")
    tx = vbus(ch)
    for i in range(5):
        tx.send(msg(0x100 + i))
    time.sleep(0.2)  # these five have waited 0.2 s in the queue
    tx.send(msg(0x200))
    tx.send(msg(0x201))
    fed: list[tuple[can.Message, float]] = []
    assert gw.shed(time.monotonic() + 5.0, 0.1, sink(fed)) == 5
    assert [m.arbitration_id for m, _ in fed] == [0x200]  # fresh: fed, and the shedding ends
    assert gw.stats.shed == 5
    out: list[tuple[can.Message, float]] = []
    gw.drain(sink(out))
    assert [m.arbitration_id for m, _ in out] == [0x201]  # left for the next slot
    gw.shutdown()
    tx.shutdown()


def test_link_is_up() -> None:
    assert link_is_up("lo")
    assert not link_is_up("qvnosuch0")
    assert not link_is_up("")
    assert not link_is_up("x" * 20)


def test_is_gone() -> None:
    assert is_gone(can.CanOperationError("Failed to receive: Network is down", 100))
    assert is_gone(OSError(19, "No such device"))
    assert not is_gone(can.CanOperationError("Failed to transmit", 105))
    assert not is_gone(can.CanOperationError("could not unpack received message"))
    # udp_multicast when the interface of its group goes down: no route any more
    lost = can.CanOperationError("failed to send via socket")
    lost.__cause__ = OSError(101, "Network is unreachable")
    assert is_gone(lost)


def stamped(i: int, age: float) -> can.Message:
    """A frame the kernel received ``age`` seconds ago (its wall-clock receive stamp)."""
    m = msg(i)
    m.timestamp = time.time() - age
    return m


def queue_stamped(ch: str, frames: list[tuple[int, float]]) -> can.BusABC:
    tx = vbus(ch, preserve_timestamps=True)
    for i, age in frames:
        tx.send(stamped(i, age))
    return tx  # the virtual bus queues at once, in the sender's thread


def test_a_late_wake_up_still_takes_the_frames_received_before_the_deadline() -> None:
    # the loop woke 5 ms after its deadline: two frames came in before the deadline
    # (10 and 8 ms ago) and belong to that slot, as a replay of the bus's candump
    # would vote them; the one 2 ms ago is the next slot's, held back, not lost
    # (on the monotonic clock: the stamps' ages grow as the deadline's does)
    ch = channel()
    gw = GatewayBus(lambda: vbus(ch), name="test")
    gw.late_take_s = 60.0  # a slow machine's scheduling never ends the take here
    deadline = time.monotonic() - 0.005
    tx = queue_stamped(ch, [(0x101, 0.010), (0x102, 0.008), (0x103, 0.002), (0x104, 0.001)])
    out: list[tuple[can.Message, float]] = []
    assert gw.take_late(deadline, sink(out)) == 2
    assert [m.arbitration_id for m, _ in out] == [0x101, 0x102]
    assert gw.holding and gw.stats.taken_late == 2 and gw.stats.backlog_slots == 0
    assert gw.take_late(deadline, sink(out)) == 0  # once per deadline
    nxt: list[tuple[can.Message, float]] = []
    assert gw.wait(time.monotonic() + 0.1, sink(nxt)) == 2  # the held frame first, then the queue
    assert [m.arbitration_id for m, _ in nxt] == [0x103, 0x104] and not gw.holding
    gw.shutdown()
    tx.shutdown()


class Queued:
    """A bus on a fake clock with ``frames`` (id, age) queued; its sink costs 1 ms a frame."""

    def __init__(self, frames: list[tuple[int, float]], late_take_s: float) -> None:
        ch = channel()
        self.clock = FakeClock()
        self.gw = GatewayBus(lambda: vbus(ch), name="test", clock=self.clock)
        self.gw.late_take_s = late_take_s
        self.tx = queue_stamped(ch, frames)
        self.seen: list[int] = []

    def sink(self, m: can.Message, t: float) -> None:
        self.seen.append(m.arbitration_id)
        self.clock.t += 0.001

    def close(self) -> None:
        self.gw.shutdown()
        self.tx.shutdown()


#: 20 frames received half a second ago and just after
FLOOD = [(0x100 + i, 0.5 - i * 0.001) for i in range(20)]


def test_taking_late_frames_is_bounded_and_the_rest_is_a_backlog_to_shed() -> None:
    # a flood received before the deadline: taken for at most late_take_s past it,
    # then the slot steps; what is left is counted as a backlog (the loop sheds it)
    f = Queued(FLOOD, late_take_s=0.0035)
    gw = f.gw
    assert gw.take_late(f.clock.t, f.sink) == 4
    assert f.seen == [0x100, 0x101, 0x102, 0x103]
    assert gw.stats.backlog_slots == 1 and gw.stats.taken_late == 4 and not gw.holding
    fed: list[tuple[can.Message, float]] = []
    assert gw.shed(f.clock.t + 1.0, 0.1, sink(fed)) == 16  # all of them stale
    f.close()


def test_a_frame_without_a_receive_stamp_is_not_known_early_and_is_held() -> None:
    ch = channel()
    clock = FakeClock()
    gw = GatewayBus(lambda: vbus(ch), name="test", clock=clock)
    gw.late_take_s = 0.05
    tx = vbus(ch, preserve_timestamps=True)
    unstamped = msg(0x111)
    unstamped.timestamp = 0.0
    tx.send(unstamped)
    tx.send(stamped(0x112, 10.0))  # behind it in the queue: waits with it
    out: list[tuple[can.Message, float]] = []
    assert gw.take_late(clock.t, sink(out)) == 0 and gw.holding
    assert gw.shed(clock.t + 1.0, 0.1, sink(out)) == 0  # a held frame is fresh: nothing shed
    assert [m.arbitration_id for m, _ in out] == [0x111]
    gw.shutdown()
    tx.shutdown()


def test_without_a_late_take_the_drain_stops_at_its_deadline_as_before() -> None:
    # late_take_s = 0 (the monitor, a calibration): nothing is taken past the deadline
    f = Queued([(0x101, 0.010), (0x102, 0.008)], late_take_s=0.0)
    assert f.gw.drain(f.sink, until=f.clock.t - 0.005) == 0
    assert f.seen == [] and f.gw.stats.backlog_slots == 1 and f.gw.stats.taken_late == 0
    f.close()


@pytest.mark.realtime
def test_two_buses_a_frame_held_on_one_is_handed_on_without_waiting_for_new_ones() -> None:
    # bus b held a frame back for the next slot; nothing new comes on either bus:
    # the next wait hands it on at once (tagged with its bus), not at the deadline
    # (the wall clock: the wait's return within 2 s of a 5 s deadline)
    from gateway.canbus.busset import BusSet

    chans = [channel(), channel()]
    gws = [GatewayBus(lambda c=c: vbus(c), name=c) for c in chans]  # type: ignore[misc]
    buses = BusSet(gws, ["a", "b"])
    buses.set_late_take(60.0)
    deadline = time.monotonic() - 0.005
    tx = queue_stamped(chans[1], [(0x201, 0.010), (0x202, 0.001)])
    reader = gws[1].bus
    until = time.monotonic() + 10.0  # the reader thread moves them to its queue
    while getattr(reader, "received", 0) < 2 and time.monotonic() < until:
        time.sleep(0.005)
    got: list[tuple[str, int]] = []

    def put(m: can.Message, t: float) -> None:
        got.append((str(m.channel), m.arbitration_id))

    assert buses.take_late(deadline, put) == 1 and gws[1].holding
    assert got == [("b", 0x201)]
    t0 = time.monotonic()
    assert buses.wait(t0 + 5.0, put) == 1
    assert got[-1] == ("b", 0x202) and time.monotonic() - t0 < 2.0
    buses.shutdown()
    tx.shutdown()


def test_a_wake_up_later_than_the_take_bound_still_has_its_time_to_take() -> None:
    # woke 100 ms after the deadline, with a 50 ms bound: the bound runs from the
    # wake-up, so the frames received before the deadline are still taken
    f = Queued([(0x101, 0.5), (0x102, 0.4)], late_take_s=0.05)
    assert f.gw.take_late(f.clock.t - 0.1, f.sink) == 2
    assert f.gw.stats.backlog_slots == 0
    f.close()


def test_a_drain_busy_at_its_deadline_stops_there_the_flood_rule() -> None:
    # the loop was taking frames when the deadline came (more came than the slot could
    # take): it steps on time, the rest is a backlog to shed, nothing is taken late
    f = Queued(FLOOD, late_take_s=0.05)
    gw = f.gw
    until = f.clock.t + 0.0035
    assert gw.drain(f.sink, until=until) == 4
    assert gw.stats.backlog_slots == 1 and gw.stats.taken_late == 0
    assert gw.take_late(until, f.sink) == 0  # the loop's call after its wait: nothing
    assert f.seen == [0x100, 0x101, 0x102, 0x103] and gw.stats.backlog_slots == 1
    f.close()
