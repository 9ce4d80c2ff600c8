"""The health frame: the status roles the 8-byte heartbeat has no room for, on a second
status message (``status: [heartbeat, health]``; the bench's QV_Health, 0x3F2).

The config side (which role goes on which message, the one-line errors), then every
counter moving on the frame a receiver decodes: the live loop on virtual time over
python-can's virtual bus for outages, skipped deadlines, record drops and bus-off
reports; the stepping core for E2E failures; stale frames shed from a real queue.
"""

from __future__ import annotations

import sqlite3
import time
import uuid
from collections.abc import Callable
from typing import Any

import can
import cantools
import pytest
from kit import BENCH_DBC, BENCH_YAML, VirtualGateway, bench_dict, demo_dict

from gateway.canbus.bus import GatewayBus
from gateway.canbus.clock import Clock
from gateway.canbus.dbcgen import plan
from gateway.daemon import builder
from gateway.daemon.loop import Loop
from gateway.daemon.record_writer import RecordWriter
from gateway.errors import BusError, ConfigError, DbcError
from gateway.files.config import STATUS_ROLES, BusConfig, load_config, parse_config
from gateway.files.record import Record

HEARTBEAT = {r.name for r in STATUS_ROLES if r.generated}
HEALTH = {r.name for r in STATUS_ROLES if not r.generated}


def roles(st: Any) -> set[str]:
    return {s.role for s in st.signals}


# ------------------------------------------------------------------------- the config


def test_the_bench_config_puts_every_role_on_one_of_its_two_messages() -> None:
    config = load_config(BENCH_YAML)
    assert config.status is not None and config.health is not None
    assert (config.status.message, config.status.frame_id) == ("QV_Status", 0x3F0)
    assert (config.health.message, config.health.frame_id) == ("QV_Health", 0x3F2)
    assert roles(config.status) == HEARTBEAT and roles(config.health) == HEALTH
    assert config.health.generated == HEALTH  # quadvote dbc makes all of them there
    assert config.status_messages == (config.status, config.health)
    assert config.health.key == "status[1]"
    # and e2e's default E2E status name still follows the heartbeat's prefix
    assert load_config(BENCH_YAML.with_name("bench-e2e.yaml")).health is not None


def test_one_status_message_carries_every_role_as_before() -> None:
    data = bench_dict()
    data["status"] = {"message": "QV_Status", "frame_id": 0x3F0}
    config = parse_config(data, "<test>", BENCH_YAML.parent)
    assert config.health is None and config.status is not None
    assert roles(config.status) == HEARTBEAT | HEALTH  # filled where the DBC has them
    assert config.status.generated == HEARTBEAT  # generated: the heartbeat's only


def test_a_role_named_on_a_message_moves_there() -> None:
    data = bench_dict()
    data["status"] = [
        {"message": "S", "signals": {"frames_shed": "S_Shed", "mode": None}},
        {"message": "H", "prefix": "GW", "signals": {"cycles": "H_Cycle"}},
    ]
    config = parse_config(data, "<test>", BENCH_YAML.parent)
    st, health = config.status, config.health
    assert st is not None and health is not None
    assert roles(st) == HEARTBEAT - {"cycles", "mode"} | {"frames_shed"}
    assert roles(health) == HEALTH - {"frames_shed"} | {"cycles"}
    names = {s.role: s.name for s in health.signals}
    assert names["cycles"] == "H_Cycle" and names["disconnects"] == "GW_Disconnects"
    assert "S_Shed" in {s.name for s in st.signals}


@pytest.mark.parametrize(
    ("status", "error"),
    [
        (
            [
                {"message": "A", "signals": {"frames_shed": "A_Shed"}},
                {"message": "B", "signals": {"frames_shed": "B_Shed"}},
            ],
            r"status\[1\]\.signals\.frames_shed: frames_shed is already on a signal "
            r"\(status\[0\]\.signals\.frames_shed\): a status role goes on one signal "
            r"\(got 'B_Shed'\)$",
        ),
        (["A", "B", "C"], r": status: must list one or two status messages"),
        ([], r": status: must list one or two status messages"),
        (["A", "A"], r": status\[1\]\.message: is also status\[0\]\.message \(got 'A'\)$"),
        (["A", {"message": "B", "colour": 1}], r": status\[1\]\.colour: unknown key"),
        (
            [{"message": "A", "signals": {"frames_shedd": "X"}}],
            r": status\[0\]\.signals\.frames_shedd: unknown key",
        ),
        (["A", {"message": "B C"}], r": status\[1\]\.message: must be a name"),
    ],
)
def test_status_errors_are_one_line_naming_the_key(status: Any, error: str) -> None:
    data = bench_dict()
    data["status"] = status
    with pytest.raises(ConfigError, match=error) as info:
        parse_config(data, "gw.yaml", BENCH_YAML.parent)
    assert "\n" not in str(info.value) and str(info.value).startswith("gw.yaml: ")


def test_a_heartbeat_with_more_than_a_frame_holds_is_refused_naming_the_key() -> None:
    data = bench_dict()
    # the sixteen bits of frames_shed do not fit beside the heartbeat's 61
    data["status"] = [{"message": "S", "signals": {"frames_shed": "S_Shed"}}, "H"]
    config = parse_config(data, "gw.yaml", BENCH_YAML.parent)
    inputs = cantools.database.load_file(str(BENCH_DBC))
    for name in ("QV_Status", "QV_Health"):  # as if the DBC had none of them
        inputs.messages.remove(inputs.get_message_by_name(name))
    with pytest.raises(DbcError, match=r"gw\.yaml: status\[0\]: the status signals need 77 bits"):
        plan(config, inputs)
    data["status"][0]["signals"]["min_quality"] = None  # room made: 74 bits, still too many
    data["status"][0]["signals"].update(bus_errors=None, frames_rejected=None)
    config = parse_config(data, "gw.yaml", BENCH_YAML.parent)
    made = {m.name: m for m in plan(config, inputs)}
    assert {s.name for s in made["S"].signals} >= {"S_Shed", "QV_Cycle"}
    assert "QV_FramesShed" not in {s.name for s in made["H"].signals}
    assert {s.name for s in made["H"].signals} == {
        f"QV_{r.suffix}" for r in STATUS_ROLES if r.name in HEALTH - {"frames_shed"}
    }


# ------------------------------------------------------------------- on the bus, live


class VirtualTime(Clock):
    """The loop's clock on virtual time: a wait on the bus (at most a period) lets the time
    run to its end at once, unless frames are already queued (``queued``: the bus's
    :meth:`GatewayBus.queued`), which a real wait returns at once for; a longer span asked
    for is a measurement (log text), not a wait. ``burn(s)``: the loop's work took ``s``
    (an overrun when past the deadline)."""

    def __init__(self, period: float) -> None:
        super().__init__(1.0, zero=True)
        self.t = 100.0
        self.period = period
        self.now = lambda: self.t  # type: ignore[method-assign]
        self.queued: Callable[[], bool] = lambda: False

    def real_seconds(self, span: float) -> float:
        if self.queued():
            return 0.0
        if 0 < span <= self.period + 1e-9:
            self.t += span
            return 0.0
        return span

    def burn(self, seconds: float) -> None:
        self.t += seconds


class Link:
    """A virtual interface that goes away and comes back (``up``: its link state)."""

    def __init__(self) -> None:
        self.ch = f"qv-health-{uuid.uuid4().hex[:8]}"
        self.up = True
        self.opened: list[can.BusABC] = []

    def opener(self) -> can.BusABC:
        if not self.up:
            raise BusError(f"cannot open virtual channel {self.ch}: Network is down")
        bus = can.Bus(interface="virtual", channel=self.ch, receive_own_messages=False)
        self.opened.append(bus)
        return bus

    def down(self) -> None:
        self.up = False
        self.opened[-1].shutdown()


def health_of(db: Any, frames: list[can.Message]) -> list[dict[str, int]]:
    msg = db.get_message_by_name("QV_Health")
    return [
        msg.decode(bytes(f.data), decode_choices=False)
        for f in frames
        if f.arbitration_id == msg.frame_id
    ]


def test_outages_skipped_deadlines_record_drops_and_bus_off_move_on_the_health_frame(
    tmp_path: Any,
) -> None:
    data = demo_dict()
    data["status"] = ["QV_Status", "QV_Health"]  # the embedded DBC has both
    gw = builder.build(parse_config(data, "<demo with health>", BENCH_YAML.parent))
    period = gw.settings.period_s
    clock = VirtualTime(period)
    link = Link()
    bus = GatewayBus(
        link.opener, name="virtual", clock=clock, resume_s=0.05, link_check=lambda: link.up
    )
    clock.queued = bus.queued
    # no filters: python-can's software filters would drop the error frames, which a
    # SocketCAN socket takes through its error mask
    # the maintenance record, locked by another writer: the loop's entries queue up, the
    # queue of two fills, and the rest are dropped and counted
    path = tmp_path / "rec.sqlite"

    def quick() -> Record:
        record = Record(path)
        record.conn.execute("PRAGMA busy_timeout = 20")
        return record

    writer = RecordWriter(path, maxsize=2, opener=quick)
    lock = sqlite3.connect(str(path), isolation_level=None)
    lock.execute("BEGIN EXCLUSIVE")
    tx = can.Bus(interface="virtual", channel=link.ch, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=link.ch, receive_own_messages=False)
    seen: list[can.Message] = []
    marks: dict[str, int] = {}

    def after_slot(loop: Any) -> None:
        while (m := rx.recv(0)) is not None:
            seen.append(m)
        slot = loop.stepper.slot
        if slot == 20:  # this slot's work runs 2.5 periods long: two deadlines skipped
            clock.burn(2.5 * period)
        elif slot == 40:
            for _ in range(3):  # three bus-off reports (linux/can/error.h: CAN_ERR_BUSOFF)
                tx.send(can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8)))
        elif slot == 60:
            marks["down"] = len(seen)
            link.down()
        elif slot == 90:
            link.up = True
        elif slot == 150:
            loop.request_stop()

    loop = Loop.of(gw, bus, clock=clock, record=writer, after_slot=after_slot)
    try:
        stats = loop.run()
        counters = loop.counters()
    finally:
        lock.execute("ROLLBACK")
        lock.close()
        writer.close()
        bus.shutdown()
        tx.shutdown()
        rx.shutdown()
    health = health_of(gw.db, seen)
    assert health and len(health) == len([f for f in seen if f.arbitration_id == 0x3F0])
    first, last = health[0], health[-1]
    assert all(v == 0 for v in first.values()), first  # nothing to count at the start
    # each counter, as the loop counted it, on the last frame a receiver got
    assert last["QV_SkippedDeadlines"] == stats.missed_deadlines == 2
    assert last["QV_BusOffCount"] == 3
    assert last["QV_Disconnects"] == 1 == counters["disconnects"]  # one outage, one count
    before = health_of(gw.db, seen[: marks["down"]])
    assert before[-1]["QV_Disconnects"] == 0
    assert 0 < last["QV_RecordDropped"] <= writer.stats.dropped
    assert last["QV_FramesShed"] == last["QV_BacklogCycles"] == 0  # no overload here
    # counts since start: never back
    for name in last:
        values = [h[name] for h in health]
        assert values == sorted(values), name


def test_stale_frames_shed_from_a_real_queue_are_counted_on_the_health_frame() -> None:
    data = demo_dict()
    data["status"] = ["QV_Status", "QV_Health"]
    gw = builder.build(parse_config(data, "<demo with health>", BENCH_YAML.parent))
    ch = f"qv-health-{uuid.uuid4().hex[:8]}"
    bus = GatewayBus.open(BusConfig("virtual", ch), gw.pipeline.can_filters())
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    loop = Loop.of(gw, bus)
    try:
        aoa1 = gw.db.get_message_by_name("AOA_1_Data")
        for _ in range(7):
            tx.send(
                can.Message(
                    arbitration_id=aoa1.frame_id, data=bytes(aoa1.length), is_extended_id=False
                )
            )
        time.sleep(0.2)  # they have waited 0.2 s: stale, at any load (a bound from below)
        fed: list[can.Message] = []
        assert bus.shed(time.monotonic() + 60.0, 0.1, lambda m, t: fed.append(m)) == 7
        frames = loop.stepper.status_frames(loop.counters())
    finally:
        bus.shutdown()
        tx.shutdown()
    (health,) = health_of(gw.db, frames)
    assert health["QV_FramesShed"] == 7 and fed == []


@pytest.mark.parametrize("mode", ["timer", "frame"])
def test_a_step_longer_than_its_period_still_sheds_the_stale_frames(mode: str) -> None:
    """Found on the vcan bench in a starved guest: a step that costs more than its period
    (here 1.5 periods of virtual time, decoding a frame a twentieth) left timer mode no
    time to shed (its quarter period counted from before the step), so it voted the
    queue's oldest frames slot after slot, with QV_FramesShed at 0."""
    data = demo_dict()
    data["status"] = ["QV_Status", "QV_Health"]
    gw = builder.build(parse_config(data, "<demo with health>", BENCH_YAML.parent), mode=mode)
    period = gw.settings.period_s
    clock = VirtualTime(period)
    ch = f"qv-health-{uuid.uuid4().hex[:8]}"
    bus = GatewayBus.open(BusConfig("virtual", ch), gw.pipeline.can_filters(), clock=clock)
    clock.queued = bus.queued
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    pipeline = gw.pipeline
    feed, step = pipeline.feed, pipeline.step

    def slow_feed(msg: can.Message, t: float) -> None:
        clock.burn(period / 20)
        feed(msg, t)

    def slow_step(t: float) -> Any:
        clock.burn(1.5 * period)
        return step(t)

    pipeline.feed, pipeline.step = slow_feed, slow_step  # type: ignore[method-assign]
    seen: list[can.Message] = []

    def after_slot(loop: Any) -> None:
        while (m := rx.recv(0)) is not None:
            seen.append(m)
        if loop.stepper.slot >= 12:
            loop.request_stop()

    loop = Loop.of(gw, bus, clock=clock, after_slot=after_slot)
    flood = 400
    try:
        aoa1 = gw.db.get_message_by_name("AOA_1_Data")
        for _ in range(flood):
            tx.send(
                can.Message(
                    arbitration_id=aoa1.frame_id, data=bytes(aoa1.length), is_extended_id=False
                )
            )
        time.sleep(0.2)  # they have waited 0.2 s: stale, at any load (a bound from below)
        loop.run()
    finally:
        bus.shutdown()
        tx.shutdown()
        rx.shutdown()
    fed = pipeline.stats.frames
    assert bus.stats.backlog_slots >= 1
    # the first slot decoded what its time allowed (20 frames); the rest were shed at once
    assert fed <= 2 * 20 and bus.stats.shed == flood - fed
    health = health_of(gw.db, seen)
    assert health[-1]["QV_FramesShed"] == bus.stats.shed
    assert health[-1]["QV_BacklogCycles"] == bus.stats.backlog_slots


def test_e2e_failures_move_on_the_health_frame() -> None:
    config = load_config(BENCH_YAML.with_name("bench-e2e.yaml")).with_bus("virtual", "x")
    vg = VirtualGateway(config)
    vg.play([None] * 2)
    assert vg.health()[-1]["QV_E2EFailures"] == 0
    faults = ["bad_crc", "", "", ""]
    for k in range(5):  # AOA lane 1's frames corrupted, one a cycle
        frames = vg.encoder.encode(0, [3.0] * 4, [True] * 4, e2e_faults=faults)
        t = vg.t_of(vg.cycle + 0.3)
        vg.feed([(f, t + 1e-4 * i) for i, f in enumerate(frames)], until=vg.t_of(vg.cycle + 1))
        vg.cycle += 1
        assert vg.health()[-1]["QV_E2EFailures"] == k + 1
    assert vg.pipeline.stats.e2e_failures == 5
    assert len(vg.health()) == len(vg.status()) == vg.stepper.stats.steps
