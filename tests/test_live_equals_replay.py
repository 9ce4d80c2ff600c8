"""Live equals replay: the paper scenario played on the virtual bus into the live loop (frame
mode), inputs and outputs captured; ``quadvote replay`` of the captured inputs gives exactly
the same voted frames, cycle for cycle.

The live side is the gateway as ``quadvote run`` builds it (:func:`gateway.daemon.builder.load`,
:class:`gateway.daemon.loop.Loop`, :class:`gateway.canbus.bus.GatewayBus` on python-can's
``virtual`` interface), on virtual time so that the test is the same run on any machine under any
load: :class:`PlayingClock` is the loop's clock, and whenever the loop waits on the bus it
plays the sensor frames due before the loop's deadline onto the bus at their own time
(the loop takes them off the bus stamped with that time), then lets time run to the
deadline. Nothing else is faked: the frames cross python-can's virtual bus both ways.
"""

from __future__ import annotations

import dataclasses
import time
import uuid

import can
import yaml
from kit import DATA, ROOT

from gateway.canbus.bus import GatewayBus
from gateway.canbus.clock import Clock
from gateway.cli import main
from gateway.daemon.builder import load
from gateway.daemon.loop import Loop
from gateway.files.logs import read_logs
from gateway.files.logs.write import LogWriter
from gateway.tools.simulate import Simulation, load_scenario

CONFIG = DATA / "demo.yaml"  # the embedded default: AOA with the paper's parameters
SCENARIO = ROOT / "config" / "scenarios" / "paper.yaml"


class PlayingClock(Clock):
    """Virtual time that plays scheduled frames onto a bus when the loop waits for them."""

    def __init__(self, start: float, frames: list[tuple[can.Message, float]], sender: can.BusABC):
        super().__init__(1.0, zero=True)
        self.t = start
        self.now = lambda: self.t  # type: ignore[method-assign]
        self.frames = frames
        self.next = 0
        self.sender = sender
        self.played: list[tuple[can.Message, float]] = []

    def real_seconds(self, span: float) -> float:
        """The loop is about to wait ``span`` (to its deadline): play what is due before it,
        else let the time run to the deadline. Never a real wait."""
        end = self.t + span
        if self.next < len(self.frames) and self.frames[self.next][1] < end:
            t = self.frames[self.next][1]
            self.t = t
            while self.next < len(self.frames) and self.frames[self.next][1] == t:
                msg = self.frames[self.next][0]
                self.send(msg)
                self.played.append((msg, t))
                self.next += 1
            self.settle()
        else:
            self.t = max(self.t, end)
        return 0.0

    def send(self, msg: can.Message) -> None:
        self.sender.send(msg)

    def settle(self) -> None:
        """The frames just sent are where the loop's wait sees them (the virtual bus: at once)."""


def _run_live(gw, bus, clock, monitor, n_frames):
    """The loop on ``bus`` until every frame is played; (its statistics, the outputs seen)."""
    out_ids = {gw.db.get_message_by_name(v.output.message).frame_id for v in gw.config.variables}
    live_out: list[can.Message] = []

    def after_slot(loop) -> None:
        while (m := monitor.recv(0)) is not None:
            if m.arbitration_id in out_ids:
                live_out.append(m)
        if clock.next >= n_frames:
            loop.request_stop()

    loop = Loop.of(gw, bus, clock=clock, after_slot=after_slot)
    try:
        return loop.run(), live_out
    finally:
        bus.shutdown()
        monitor.shutdown()


def _replay_equals(tmp_path, config, played, live_out, steps, out_ids, channel=None):
    """The captured inputs as a candump log, replayed in frame mode: the same voted frames."""
    captured = tmp_path / "captured.log"
    with LogWriter(captured, "log") as w:
        for msg, t in played:
            if channel is not None:
                msg.channel = channel(msg)
            w.write(msg, t)
    outdir = tmp_path / "replay"
    args = ["replay", str(captured), "-c", str(config), "-o", str(outdir), "--mode", "frame"]
    assert main(args) == 0
    replay_out = [m for m, _ in read_logs([outdir / "captured.log"]) if m.arbitration_id in out_ids]
    assert len(live_out) == len(replay_out) == steps
    for k, (a, b) in enumerate(zip(live_out, replay_out, strict=True)):
        assert (a.arbitration_id, bytes(a.data)) == (b.arbitration_id, bytes(b.data)), k


def test_live_equals_replay(tmp_path):
    channel = f"qv-live-{uuid.uuid4().hex[:8]}"
    gw = load(CONFIG, interface="virtual", channel=channel, mode="frame")
    sim = Simulation(load_scenario(SCENARIO), gw.config, gw.db)
    # a sensor burst is not one instant: the frames of a cycle leave 10 us apart
    frames = [(m, t + 10e-6 * (k % 4)) for k, (m, t) in enumerate(sim.frames())]
    sender = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    monitor = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    # the live grid starts where the replay of the captured log starts its own
    clock = PlayingClock(frames[0][1] - gw.settings.period_s / 2, frames, sender)
    bus = GatewayBus.open(gw.config.bus, gw.pipeline.can_filters(), clock=clock)
    out_ids = {gw.db.get_message_by_name(v.output.message).frame_id for v in gw.config.variables}
    try:
        stats, live_out = _run_live(gw, bus, clock, monitor, len(frames))
    finally:
        sender.shutdown()
    assert len(clock.played) == len(frames) == 4 * sim.n_cycles
    assert stats.frame_steps == sim.n_cycles  # every cycle stepped on its sensors' frames
    _replay_equals(tmp_path, CONFIG, clock.played, live_out, stats.steps, out_ids)
    # and what was voted is the paper's: quality 0 at the end, voted value frozen at 6.45
    vote = gw.db.get_message_by_name("AOA_Vote")
    last = vote.decode(bytes(live_out[-1].data), decode_choices=False)
    assert last["AOA_Quality"] == 0 and abs(last["AOA_Voted"] - 6.45) < 0.01


class DualPlayingClock(PlayingClock):
    """:class:`PlayingClock` on two buses: each frame onto the bus its channel names, and
    the time stands still until the gateway's reader thread of that bus has it (the loop's
    one ``select`` then sees it, as the deadline has not passed)."""

    def __init__(self, start, frames, senders, readers):
        super().__init__(start, frames, None)
        self.senders, self.readers = senders, readers
        self.sent = dict.fromkeys(senders, 0)

    def send(self, msg: can.Message) -> None:
        self.senders[msg.channel].send(msg)
        self.sent[msg.channel] += 1

    def settle(self) -> None:
        for name, n in self.sent.items():
            reader = self.readers[name]()
            while reader is not None and reader.received < n:
                time.sleep(1e-4)


def test_live_equals_replay_on_two_buses(tmp_path):
    """The paper scenario on buses A and B (every frame on both, B's copy 0.2 ms later, A
    cut for a second mid-run): live in frame mode, the captured two-channel candump log
    replayed through the config's channel map gives the same voted frames."""
    from kit.dual import dual_dict

    from gateway.canbus.busset import BusSet
    from gateway.files.schema import Section
    from gateway.tools.simulate.buses import parse_bus_faults

    names = {"A": f"qva{uuid.uuid4().hex[:6]}", "B": f"qvb{uuid.uuid4().hex[:6]}"}
    data = dual_dict(channels=(names["A"], names["B"]))
    config_path = tmp_path / "dual.yaml"
    config_path.write_text(yaml.safe_dump(data))
    gw = load(config_path, mode="frame")
    spec = load_scenario(SCENARIO)
    faults = {"A": {"cut": {"start_s": 10.0, "end_s": 11.0}}, "B": {"delay_s": 0.0002}}
    buses_spec = parse_bus_faults(Section({"buses": faults}, "", "test"), spec.duration_s)
    spec = dataclasses.replace(spec, buses=buses_spec)
    sim = Simulation(spec, gw.config, gw.db)
    frames = [(m, t + 10e-6 * (k % 8)) for k, (m, t) in enumerate(sim.frames())]
    senders = {n: can.Bus(interface="virtual", channel=c, receive_own_messages=False)
               for n, c in names.items()}  # fmt: skip
    monitor = can.Bus(interface="virtual", channel=names["B"], receive_own_messages=False)
    buses: list[GatewayBus] = []
    readers = {n: (lambda i=i: buses[i].bus) for i, n in enumerate(names)}
    clock = DualPlayingClock(frames[0][1] - gw.settings.period_s / 2, frames, senders, readers)
    for n, b in zip(names, gw.config.buses, strict=True):
        buses.append(GatewayBus.open(b, gw.pipeline.can_filters(n), clock=clock))
    bus_set = BusSet(buses, list(names))
    out_ids = {gw.db.get_message_by_name(v.output.message).frame_id for v in gw.config.variables}
    try:
        stats, live_out = _run_live(gw, bus_set, clock, monitor, len(frames))
    finally:
        for s in senders.values():
            s.shutdown()
    assert len(clock.played) == len(frames) == 8 * sim.n_cycles - 4 * 100  # A cut 1 s
    assert stats.frame_steps == sim.n_cycles
    red = gw.pipeline.redundancy
    assert red.counts[1].duplicates > 0 and red.counts[0].frames == 4 * (sim.n_cycles - 100)
    # candump: each bus on its interface name, mapped back by the config's log channels
    _replay_equals(
        tmp_path, config_path, clock.played, live_out, stats.steps, out_ids,
        channel=lambda m: names[m.channel],
    )  # fmt: skip
