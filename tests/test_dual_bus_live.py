"""The live loop on two python-can virtual channels (buses A and B): a bus closed mid-run
and a flood on one bus, on the wall clock (marker ``realtime``: counts and generous
bounds a loaded 2-core machine meets)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can
import pytest
from kit import run_in_thread, wait_for
from kit.dual import DualSensors, collect, make_dual_rig

from gateway.canbus.codec import decode
from gateway.daemon.record_writer import RecordWriter
from gateway.files.record import Record, read_events

pytestmark = pytest.mark.realtime


def _record(tmp_path: Path) -> tuple[Path, RecordWriter]:
    path = tmp_path / "dual.db"
    return path, RecordWriter(path, opener=lambda: Record(path, instance="test"))


def test_a_bus_closed_mid_run_costs_no_quality_and_is_reported_once(tmp_path: Path) -> None:
    rig = make_dual_rig()
    path, record = _record(tmp_path)
    rig.loop.record = record
    monitor_b = rig.vbus("B")
    sensors = DualSensors(rig)
    sensors.start()
    thread = run_in_thread(rig.loop)
    out_ids = rig.out_ids()
    vote = rig.db.get_message_by_name("AOA_Vote")
    before: list[can.Message] = []
    after: list[can.Message] = []
    try:
        assert wait_for(lambda: rig.loop.stats.steps > 50)
        collect(monitor_b, before, lambda m: m.arbitration_id in out_ids)
        rig.cut("A")  # bus A goes away, and stays away
        assert wait_for(lambda: rig.buses.lost[0])
        steps = rig.loop.stats.steps
        assert wait_for(lambda: rig.loop.stats.steps > steps + 60)
        collect(monitor_b, after, lambda m: m.arbitration_id in out_ids)
    finally:
        rig.loop.request_stop()
        thread.join(10.0)
        sensors.stop()
        monitor_b.shutdown()
        rig.buses.shutdown()
        record.close()
    quality = [decode(vote, m.data)["AOA_Quality"] for m in before + after]
    assert len(after) >= 60 and set(quality) == {4}, set(quality)  # outputs still on B
    a, b = rig.buses.buses
    assert a.stats.disconnects == 1 and b.stats.disconnects == 0
    assert rig.loop.stats.missed_deadlines <= rig.loop.stats.slots // 20  # a loaded machine
    rows = read_events(path)
    kinds = [r.kind for r in rows]
    assert kinds.count("bus_lost") == 1 and kinds.count("bus_restored") == 0, kinds
    lost = next(r for r in rows if r.kind == "bus_lost")
    assert lost.detail.startswith("A: interface lost") and "voting on B" in lost.detail
    health = [r.detail for r in rows if r.kind == "bus_health"]
    assert any(d.startswith("A: 1 disconnects") for d in health), health
    assert any(d.startswith("B: 0 disconnects") for d in health), health


def test_a_flood_on_one_bus_does_not_starve_the_other() -> None:
    """B floods (a babbling node sending as fast as it can) while both buses carry the
    sensors: A's frames are all taken, the vote stays at quality 4 on time, and only
    B's stale frames are shed."""
    rig = make_dual_rig()
    monitor_a = rig.vbus("A")
    sensors = DualSensors(rig)
    stop = threading.Event()
    flooded = [0]

    def flood() -> None:
        bus = rig.vbus("B")
        junk = can.Message(arbitration_id=0x001, is_extended_id=False, data=b"\xff" * 8)
        # bursts of 20 frames a millisecond at most: several times A's traffic, yet a
        # babbler of this process must not take the interpreter lock the loop needs
        while not stop.is_set():
            for _ in range(20):
                bus.send(junk)
            flooded[0] += 20
            time.sleep(0.001)
        bus.shutdown()

    flooder = threading.Thread(target=flood, daemon=True)
    sensors.start()
    thread = run_in_thread(rig.loop)
    out_ids = rig.out_ids()
    seen: list[can.Message] = []
    red = rig.loop.pipeline.redundancy
    try:
        assert wait_for(lambda: rig.loop.stats.steps > 30)
        a0 = red.counts[0].accepted + red.counts[0].duplicates
        cycles0 = rig.loop.stats.steps
        missed0 = rig.loop.stats.missed_deadlines
        flooder.start()
        time.sleep(1.5)
        collect(monitor_a, seen, lambda m: m.arbitration_id in out_ids)
        a1 = red.counts[0].accepted + red.counts[0].duplicates
        cycles1 = rig.loop.stats.steps
        missed1 = rig.loop.stats.missed_deadlines
    finally:
        stop.set()
        flooder.join(5.0)
        rig.loop.request_stop()
        thread.join(10.0)
        sensors.stop()
        monitor_a.shutdown()
        rig.buses.shutdown()
    # a machine too loaded to hold the rate under the flood cannot judge starvation: the
    # sensors time out for want of CPU, not for want of A's frames; say so, not a wrong bound
    missed = missed1 - missed0
    assert missed <= 0.1 * (cycles1 - cycles0 + missed), (
        f"cannot judge: the loop skipped {missed} of {cycles1 - cycles0 + missed} deadlines "
        "during the flood (this machine could not hold the rate)"
    )
    assert flooded[0] > 5 * (a1 - a0)  # B carried several times A's traffic
    # A's sensor frames kept coming in: four per cycle (a loaded machine: 3 of 4 at least)
    assert a1 - a0 >= 3 * (cycles1 - cycles0), (a1 - a0, cycles1 - cycles0)
    vote = rig.db.get_message_by_name("AOA_Vote")
    quality = {decode(vote, m.data)["AOA_Quality"] for m in seen}
    assert quality == {4}, quality
    a, b = (x.stats for x in rig.buses.buses)
    # stale frames shed, if any, are mostly the flood's, on B (A's few: frames of A that waited a
    # period behind the flood's threads for the GIL, on a loaded machine)
    assert a.shed <= b.shed, (a.shed, b.shed)
