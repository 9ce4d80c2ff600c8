"""A SIGHUP reload: what it carries over, and that it can never take a slot from the loop.

What a reload keeps of the voter (state, samples, fault history) is tested on the
stepping core in tests/test_stepper.py. Here: the counters since start, the reload
read and built in a child process (bounded in time and memory, killed when it
overruns), the loop on virtual time through a hundred SIGHUPs with bad, huge,
alias-bomb and good configs, and a SIGHUP during the daemon's start-up.
"""

from __future__ import annotations

import array
import itertools
import logging
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import FunctionType, MappingProxyType
from typing import Any

import can
import numpy as np
import pytest
from kit import (
    BENCH16_YAML,
    BENCH_YAML,
    DATA,
    ROOT,
    STEADY,
    VirtualGateway,
    bench_dict,
    rate_dict,
    steady_scenario,
    unique_channel,
    wait_for,
    write_config,
)
from kit.worktime import WorkTime

from gateway.daemon import builder, reload
from gateway.daemon.loop import Loop
from gateway.daemon.record_writer import RecordWriter
from gateway.daemon.reload import Reloader
from gateway.files.config import parse_config
from gateway.files.record import read_events
from gateway.tools.simulate import Simulation, load_scenario

SCENARIOS = ROOT / "config" / "scenarios"

#: linux/can/error.h: the controller went bus-off
CAN_ERR_BUSOFF = 0x00000040


def test_every_counter_carries_across_a_reload() -> None:
    """Found by the probes: QV_BusErrors 8 -> 0, QV_FramesRejected 255 -> 0 and
    QV_BusOffCount 5 -> 0 across a SIGHUP, while the counters count since start."""
    config = parse_config(bench_dict(), "<bench>", BENCH_YAML.parent)
    vg = VirtualGateway(config)
    vg.play([STEADY] * 3)
    aoa1 = vg.db.get_message_by_name("AOA_1_Data")
    junk = [can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8))] * 5
    junk += [can.Message(arbitration_id=aoa1.frame_id, is_extended_id=False, data=b"\x01")] * 4
    junk += [
        can.Message(arbitration_id=aoa1.frame_id, is_extended_id=False, is_remote_frame=True)
    ] * 3
    vg.play([STEADY], extra={0: junk})
    before = {**vg.status()[-1], **vg.health()[-1]}
    assert before["QV_BusErrors"] == 5 and before["QV_BusOffCount"] == 5
    assert before["QV_FramesRejected"] == 7
    stats = vg.pipeline.stats.as_dict()

    new = builder.build(config)  # what a SIGHUP swaps in, between two steps
    vg.stepper.swap(new.pipeline, new.settings)
    vg.play([STEADY])
    after = {**vg.status()[-1], **vg.health()[-1]}
    for name, value in before.items():
        if name in ("QV_BusOff", "QV_Cycle"):
            continue  # a state, and a counter that wraps
        assert after[name] >= value, name
    assert after["QV_BusErrors"] == 5 and after["QV_BusOffCount"] == 5
    assert after["QV_FramesRejected"] == 7 and after["QV_Cycle"] == before["QV_Cycle"] + 1
    carried = vg.pipeline.stats.as_dict()
    for name, value in stats.items():
        assert carried[name] >= value, name
    assert carried["frames"] == stats["frames"] + 12  # this cycle's three variables' frames


# -------------------------------------------------------------- the hand-over, whole


def handed_over(gw: builder.Gateway) -> builder.Gateway:
    """``gw`` pickled as a reload's child pickles it and unpickled as the loop takes it."""
    payload, costs = reload.dumps(gw)
    assert max(costs) < 0.01  # every piece small (a whole 16-variable gateway: 25-50 ms)
    handover = reload.Handover(reload.Outcome(payload, costs=costs), since=0.0)
    new = handover.advance(lambda: 1.0, 0.0)
    assert new is not None and handover.left == 0 and not handover.forced
    return new


def arrays(obj: Any, path: str, out: dict[str, np.ndarray], seen: set[int]) -> None:
    """Every numpy array reachable from ``obj``, by the path it is reached on."""
    if id(obj) in seen or isinstance(obj, (str, bytes, int, float, FunctionType, type)):
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        out[path] = obj
    elif isinstance(obj, (array.array, bytearray)):  # the buffers arrays are made on
        out[path] = np.frombuffer(obj, dtype=np.uint8)
    elif isinstance(obj, (dict, MappingProxyType)):
        for k, v in obj.items():
            arrays(v, f"{path}[{k!r}]", out, seen)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            arrays(v, f"{path}[{i}]", out, seen)
    elif hasattr(obj, "__dict__"):
        for k, v in vars(obj).items():
            arrays(v, f"{path}.{k}", out, seen)


@pytest.mark.parametrize(
    "config", [DATA / "demo.yaml", BENCH_YAML, BENCH_YAML.with_name("bench-e2e.yaml"), BENCH16_YAML]
)
def test_a_handed_over_pipeline_shares_memory_where_the_built_one_does(config: Path) -> None:
    """pickle copies every numpy array on its own, and the pipeline writes many arrays
    through views (flat, per lane): a view that came over as an array of its own was
    never written with its base (the first hand-over declared every fault twice)."""
    gw = builder.load(config)
    new = handed_over(gw)
    a: dict[str, np.ndarray] = {}
    b: dict[str, np.ndarray] = {}
    arrays(gw.pipeline, "p", a, set())
    arrays(new.pipeline, "p", b, set())
    assert a.keys() == b.keys() and len(a) > 50
    paths = list(a)
    for p in paths:
        assert a[p].dtype == b[p].dtype and np.array_equal(a[p], b[p], equal_nan=True), p
    shared = 0
    for i, p in enumerate(paths):
        for q in paths[i + 1 :]:
            together = np.may_share_memory(a[p], a[q])
            assert together == np.may_share_memory(b[p], b[q]), (p, q)
            shared += together
    assert shared > 10  # there are views to keep


@pytest.mark.parametrize(
    ("config", "scenario"),
    [
        (DATA / "demo.yaml", "paper.yaml"),
        (BENCH_YAML, "split.yaml"),
        (BENCH_YAML, "oscillation.yaml"),
        (BENCH_YAML.with_name("bench-e2e.yaml"), "bad_crc.yaml"),
        (BENCH_YAML.with_name("bench-e2e.yaml"), "frozen_counter.yaml"),
    ],
)
def test_a_handed_over_gateway_votes_as_the_one_built_here(config: Path, scenario: str) -> None:
    """The same frames through the gateway built in this process and through the one a
    reload's child hands over: the same frames out, the same fault events, cycle for
    cycle."""
    gw = builder.load(config)
    sim = Simulation(load_scenario(SCENARIOS / scenario), gw.config, gw.db)
    frames = list(sim.frames())
    origin = frames[0][1] - gw.settings.period_s / 2  # the grid replay starts on
    fresh = VirtualGateway(gw.config, origin=origin)
    copied = VirtualGateway(gw.config, origin=origin)
    copied.gw = handed_over(builder.load(config))
    copied.stepper = copied.gw.stepper(origin)
    end = origin + sim.n_cycles * fresh.period
    for vg in (fresh, copied):
        vg.feed(frames, until=end)
    assert len(fresh.steps) == len(copied.steps) == sim.n_cycles
    assert [(m.arbitration_id, bytes(m.data)) for m in fresh.sent] == [
        (m.arbitration_id, bytes(m.data)) for m in copied.sent
    ]
    events = [[e for s in vg.steps for e in s.result.events] for vg in (fresh, copied)]
    assert events[0] == events[1] and len(events[0]) > 2


# ------------------------------------------------------- a hundred SIGHUPs, no slot lost


def alias_bomb(levels: int = 9) -> str:
    """A YAML alias bomb: ``levels`` lists of nine aliases of the list before."""
    names = "abcdefghijklmnop"[:levels]
    lines = [f"{names[0]}: &{names[0]} [" + ", ".join(['"lol"'] * 9) + "]"]
    for prev, name in itertools.pairwise(names):
        lines.append(f"{name}: &{name} [" + ", ".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def variants(tmp_path: Path, reload_timeout_s: float) -> dict[str, Path]:
    """The configs a SIGHUP reads, at 20 Hz: two good ones (input timeouts of 3 and 4
    cycles), a bad one, a good one followed by 50 MB of comments, a 9-level alias bomb
    in a value."""
    base = rate_dict(20.0, timeout_cycles=3)
    base["reload"] = {"timeout_s": reload_timeout_s}
    other = rate_dict(20.0, timeout_cycles=4)
    other["reload"] = base["reload"]
    out = {
        "good_a": write_config(tmp_path, base, name="good_a.yaml"),
        "good_b": write_config(tmp_path, other, name="good_b.yaml"),
        "bad": write_config(tmp_path, {**base, "rate_hz": -5}, name="bad.yaml"),
    }
    text = out["good_a"].read_text()
    out["huge"] = tmp_path / "huge.yaml"
    with out["huge"].open("w") as f:
        f.write(text)
        line = "# " + "x" * 97 + "\n"
        f.write(line * (50 * 1024 * 1024 // len(line)))
    out["bomb"] = tmp_path / "bomb.yaml"
    bombed = re.sub(r"(?m)^rate_hz: .*$", "rate_hz: *i", text)
    out["bomb"].write_text(alias_bomb() + bombed)
    return out


def point(link: Path, target: Path) -> None:
    """Make ``link`` the file ``target`` (a symlink swapped in at once)."""
    tmp = link.with_name(link.name + ".new")
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(target)
    os.replace(tmp, link)


def test_a_hundred_sighups_with_bad_huge_bomb_and_good_configs_miss_no_slot(
    tmp_path: Path, restore_signals: None, caplog: pytest.LogCaptureFixture
) -> None:
    """Found by the probes: a config followed by 50 MB of comments made a 448 ms gap between
    two steps (93 overruns, 152 skipped deadlines), an alias bomb stopped the frames for
    good (RSS 2.7 GB, SIGTERM ignored). Here the loop votes at 20 Hz on virtual time whose
    slots cost the real work of the loop's thread (:class:`kit.worktime.WorkTime`), and
    takes a hundred SIGHUPs of every kind, every third while a reload is under way.

    20 Hz: on this shared 2-core VM the loop's own slots, with no reload at all, were
    seen to cost up to 9 ms of charged time (time stolen from the VM is not run-queue
    time), so a 10 ms period would judge the host, not the reload. A reload read in the
    daemon's thread costs far more than 50 ms: the YAML reader checks the 50 MB text in
    one C call, holding the interpreter lock."""
    files = variants(tmp_path, reload_timeout_s=0.5)
    link = tmp_path / "gw.yaml"
    point(link, files["good_a"])
    channel = unique_channel()
    gw = builder.load(link, interface="virtual", channel=channel, mode="timer")
    sim = Simulation(steady_scenario(gw.config), gw.config, gw.db)
    sender = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    clock = WorkTime(sim.spec.start_s, iter(sim.frames()), sender)
    bus = gw.open_bus(clock)
    order = ["good_b", "bad", "good_a", "huge", "good_b", "bomb", "good_a", "bad", "good_b"]
    schedule = [order[i % len(order)] for i in range(100)]
    sent: list[tuple[int, str, bool]] = []  # (slot, variant, while a reload was under way)
    timeouts: list[float] = []

    def after_slot(loop: Loop) -> None:
        slot = loop.stepper.slot
        timeouts.append(loop.pipeline.config.variables[0].sensors[0].timeout_s)
        if len(sent) == len(schedule):
            if not loop.reload_pending:
                loop.request_stop()
            return
        if sent and slot - sent[-1][0] < 40:
            return
        busy = loop.reload_pending
        if busy and len(sent) % 3:
            return  # two in three wait for the reload under way; every third lands on it
        name = schedule[len(sent)]
        point(link, files[name])
        os.kill(os.getpid(), signal.SIGHUP)
        sent.append((slot, name, busy))

    reloader = Reloader(link, interface="virtual", channel=channel, mode="timer", timeout_s=0.5)
    loop = Loop.of(gw, bus, clock=clock, after_slot=after_slot, reloader=reloader)
    loop.install_signal_handlers()
    reload.prepare()
    started = time.monotonic()
    try:
        with caplog.at_level(logging.INFO, logger="gateway.daemon.loop"):
            stats = loop.run(duration=3600.0)
    finally:
        bus.shutdown()
        sender.shutdown()
    lines = [r.getMessage() for r in caplog.records]
    abandoned = [m for m in lines if m.startswith("reload abandoned")]
    rejected = [m for m in lines if m.startswith("reload rejected")]
    assert time.monotonic() - started < 300
    assert len(sent) == 100 and sum(busy for *_, busy in sent) >= 10
    # every kind was read, and answered as it deserves
    assert stats.reloads >= 20 and len(rejected) >= 10
    assert any("rate_hz: must be greater than 0 (got -5)" in m for m in rejected)
    # the huge one and the bomb (or, with bounded reads, their one-line errors)
    assert len(abandoned) + len(rejected) >= 20
    assert all("not read and built within reload.timeout_s = 0.5 s" in m for m in abandoned)
    assert stats.reload_errors == len(rejected) + len(abandoned)
    assert {0.15, 0.2} <= set(timeouts)  # the good ones were swapped in
    # and not one slot lost: every deadline stepped, none skipped, no overrun
    assert stats.missed_deadlines == 0 and stats.overruns == 0, clock.charged_max_s
    assert stats.steps == stats.slots > 1000
    assert loop.stepper.quality_below_4_s()["AOA"] == 0.0
    assert clock.charged_max_s < gw.settings.period_s


def test_a_reload_needing_more_memory_than_its_bound_fails_there(tmp_path: Path) -> None:
    """The alias bomb's value, shown in the error, would take gigabytes (2.7 GB seen in
    the daemon); its worker stops at reload.memory_mb and says so in one line, or the
    bounded YAML reader (gateway.files.yamlfile) refuses it before, in one line too."""
    files = variants(tmp_path, reload_timeout_s=60.0)
    reloader = Reloader(files["bomb"], timeout_s=60.0, memory_mb=64)
    job = reloader.start()
    assert job.wait(90.0) and job.outcome is not None
    assert job.outcome.payload is None and not job.outcome.abandoned
    assert job.outcome.error in (
        f"{files['bomb']}: needs more than reload.memory_mb = 64 MB to read and build "
        "(a YAML alias bomb?)",
        f"{files['bomb']}: invalid YAML: more than 1,000,000 values with its aliases "
        "expanded (an alias bomb?)",
    )
    reloader.close()


def test_pieces_wait_for_a_slot_with_time_for_them_but_not_forever() -> None:
    gw = builder.load(DATA / "demo.yaml")
    payload, costs = reload.dumps(gw)
    handover = reload.Handover(reload.Outcome(payload, costs=costs), since=0.0)
    assert handover.advance(lambda: 0.0, 0.5) is None and handover.left == len(costs)
    assert handover.advance(lambda: 0.0, reload.HOLD_MAX_S - 0.01) is None
    new = handover.advance(lambda: 0.0, reload.HOLD_MAX_S)  # nothing fit for that long
    assert new is not None and handover.forced and handover.left == 0


def test_sigterm_during_a_reload_stops_the_daemon_promptly_with_its_stop_row(
    tmp_path: Path, restore_signals: None
) -> None:
    """Found by the probes: during the alias bomb's reload SIGTERM was ignored and the
    record got no stop row. Now the worker is killed with its server, at once."""
    files = variants(tmp_path, reload_timeout_s=60.0)
    link = tmp_path / "gw.yaml"
    point(link, files["good_a"])
    channel = unique_channel()
    gw = builder.load(link, interface="virtual", channel=channel, mode="timer")
    clock = WorkTime(0.0)
    bus = gw.open_bus(clock)
    record = RecordWriter(tmp_path / "rec.sqlite")
    asked: list[float] = []

    def after_slot(loop: Loop) -> None:
        if loop.stepper.slot == 5:
            point(link, files["bomb"])
            os.kill(os.getpid(), signal.SIGHUP)
        elif loop.stepper.slot > 5 and not asked and reloader.server_busy():
            asked.append(time.monotonic())
            os.kill(os.getpid(), signal.SIGTERM)

    reloader = Reloader(link, interface="virtual", channel=channel, timeout_s=60.0)
    loop = Loop.of(gw, bus, clock=clock, after_slot=after_slot, reloader=reloader, record=record)
    loop.install_signal_handlers()
    try:
        stats = loop.run(duration=3600.0)
        stopped = time.monotonic()
    finally:
        bus.shutdown()
        record.close()
    assert asked and stopped - asked[0] < 2.0  # the bomb's worker would have run a minute
    assert stats.reloads == 0 and stats.reload_errors == 0
    kinds = [r.kind for r in read_events(tmp_path / "rec.sqlite")]
    assert kinds[0] == "start" and kinds[-1] == "stop" and "reload" not in kinds
    assert wait_for(lambda: not reloader.server_busy(), 10.0)  # the kill takes a moment


# ----------------------------------------------------------------- SIGHUP at start-up

START_UP = """
import os, signal, sys
from gateway.canbus.bus import GatewayBus
from gateway.cli import main
from gateway.daemon import builder

def hup_first(original):
    def wrapped(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGHUP)  # start-up is here: the config, or the bus
        return original(*args, **kwargs)
    return wrapped

if sys.argv[1] == "config":
    builder.load = hup_first(builder.load)
else:
    GatewayBus.open = hup_first(GatewayBus.open)
sys.exit(main(["run", "-c", sys.argv[2], "--interface", "virtual", "--channel", sys.argv[3],
               "--duration", "3"]))
"""


@pytest.mark.parametrize("when", ["config", "bus"])
def test_a_sighup_during_start_up_is_held_and_applied_once_the_loop_runs(
    tmp_path: Path, when: str
) -> None:
    """Found by the probes: a SIGHUP during start-up ended the daemon (exit 129, nothing
    logged). Sent here while the config is read, or while the bus is opened."""
    config = write_config(tmp_path, rate_dict(20.0))
    proc = subprocess.run(
        [sys.executable, "-c", START_UP, when, str(config), unique_channel()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"SIGHUP during start-up: reloading {config} once the loop runs" in proc.stderr
    assert proc.stderr.count("reloaded ") == 1, proc.stderr
    assert "stopped: " in proc.stderr
