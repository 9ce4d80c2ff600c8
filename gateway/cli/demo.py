"""``quadvote demo``: the paper's section 4 scenario through the whole gateway, no hardware.

One process, python-can's ``virtual`` bus, the embedded config and DBC:

* the sensors are the simulator (:class:`gateway.tools.simulate.Simulation` on the
  embedded copy of ``config/scenarios/paper.yaml``), put on the bus by the
  player of ``quadvote play`` (:class:`gateway.tools.play.Player`), each frame at its
  scheduled time on the demo's clock, phase-locked to the loop's slots;
* the gateway loop exactly as ``quadvote run`` runs it, on a clock that runs
  ``--speed`` times faster than real time (scenario seconds: every persistence,
  healing time and input timeout is the paper's);
* a listener that hears the output frames on the bus and checks them against
  what the gateway sent;
* the live view on stderr (:mod:`gateway.tools.demo.view`): the four inputs, the vote,
  and why each lane is out of it;
* the summary on stdout (:mod:`gateway.tools.demo.summary`), told as section 4 tells it.

Real time is checked, not assumed. A short calibration first measures what a
cycle costs here and warns when ``--speed`` asks for more than the machine holds;
after the run every cycle's inputs are compared with what its slot votes on a
virtual clock, and the summary says for how many cycles the machine did not keep
real time. ``--virtual`` runs the stepping core on the simulator's own times
instead: no wall clock, the same timeline on any machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import shutil
import sys
import threading
import time
import uuid
from typing import Any, TextIO

HELP = "play the paper's section 4 scenario through the gateway on a virtual bus"

SPEED_DEFAULT = 1.0
#: the live view's refresh interval in a terminal (real seconds)
REFRESH_S = 0.1


def _speed(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
    if not (0.1 <= value <= 50.0):
        raise argparse.ArgumentTypeError(f"must be between 0.1 and 50 (got {text!r})")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--speed",
        type=_speed,
        default=SPEED_DEFAULT,
        metavar="X",
        help=f"play X times faster than real time (default {SPEED_DEFAULT:g}; 1 = real time)",
    )
    parser.add_argument("--no-live", action="store_true", help="no live view, only the summary")
    parser.add_argument(
        "--virtual",
        action="store_true",
        help="no wall clock: the stepping core on the simulator's own times (the same "
        "timeline on any machine, at once)",
    )
    parser.add_argument(
        "--mode", choices=("timer", "frame"), default=None, help="loop mode (default: config's)"
    )


class _ViewHandler(logging.Handler):
    """Log lines as notes of the view: above the live block, never through it."""

    def __init__(self, terminal: Any) -> None:
        super().__init__()
        self.terminal = terminal
        self.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.terminal.note(self.format(record), _width(self.terminal.stream))
        except Exception:
            self.handleError(record)


def _width(stream: TextIO, default: int = 100) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (OSError, ValueError, AttributeError):
        return shutil.get_terminal_size((default, 24)).columns


def run(args: argparse.Namespace) -> int:
    from gateway.cli.run import queued_logging
    from gateway.tools.demo.view import Terminal

    err: TextIO = sys.stderr
    tty = err.isatty() and not os.environ.get("JOURNAL_STREAM")
    terminal = Terminal(err, tty)
    listener = queued_logging(
        _ViewHandler(terminal), logging.DEBUG if getattr(args, "debug", False) else logging.WARNING
    )
    try:
        return _run(args, terminal)
    finally:
        listener.stop()


def _header(gw: Any, sim: Any, args: argparse.Namespace) -> str:
    from gateway.tools.demo.summary import PAPER

    names = ", ".join(v.name for v in sim.variables)
    clock = "on a virtual clock" if args.virtual else f"at {args.speed:g}x real time"
    return (
        f"quadvote demo: the section 4 test of {PAPER}, through the whole gateway: "
        f"{sim.n_cycles / sim.rate_hz:g} s of {names} at {sim.rate_hz:g} Hz, "
        f"{gw.settings.mode} mode, {clock}."
    )


@dataclasses.dataclass(frozen=True)
class Setup:
    """What a run plays: the gateway on a channel of its own, the scenario, its frames."""

    config: Any
    channel: str
    gw: Any
    sim: Any
    frames: list[Any]

    @classmethod
    def made(cls, mode: str | None = None) -> Setup:
        from gateway.daemon.builder import build
        from gateway.files.config import default_config
        from gateway.tools.demo.paper import paper_scenario
        from gateway.tools.simulate import Simulation

        config = default_config()
        # a channel of its own, so that two demos in one process (the tests) never meet
        channel = f"{config.bus.channel}-{uuid.uuid4().hex[:8]}"
        gw = build(config.with_bus(channel=channel), mode=mode)
        # the sensors send in the middle of each cycle: the loop may then wake up to half
        # a period late, and a frame leave up to half a period late, and each cycle still
        # votes its own frames
        spec = dataclasses.replace(paper_scenario(), phase_s=gw.settings.period_s / 2)
        sim = Simulation(spec, gw.config, gw.db)
        frames = list(sim.frames())  # made before the clock starts: the sensors only send
        return cls(config, channel, gw, sim, frames)


def _run(args: argparse.Namespace, terminal: Any) -> int:
    from gateway.daemon.builder import build
    from gateway.tools.demo.summary import summary
    from gateway.tools.demo.timeline import run_virtual

    setup = Setup.made(args.mode)
    gw, sim, frames = setup.gw, setup.sim, setup.frames
    origin, slots = sim.spec.start_s, sim.n_cycles
    header = _header(gw, sim, args)
    out: TextIO = sys.stdout
    width = _width(out) if out.isatty() else 100
    if args.virtual:
        timeline = run_virtual(gw, frames, origin, slots)
        out.write(summary(timeline, sim.fault_intervals(), header=header, width=width))
        return 0
    live = _Live(gw, sim, frames, args, terminal)
    code = live.run()
    reference = None
    if live.realtime is not None and not live.realtime.kept:
        # the timeline the run should have shown: the same frames on a virtual clock
        again = build(setup.config.with_bus(channel=setup.channel), mode=args.mode)
        reference = run_virtual(again, frames, origin, slots)
    out.write(
        summary(
            live.timeline,
            sim.fault_intervals(),
            header=header,
            width=width,
            realtime=live.realtime,
            calibration=live.calibration,
            counters=live.counters(),
            reference=reference,
            blame=live.blame,
        )
    )
    out.flush()
    return code


class _Live:
    """The live run: calibration, the sensors, the loop, the listener, the view."""

    def __init__(
        self, gw: Any, sim: Any, frames: list[Any], args: argparse.Namespace, terminal: Any
    ) -> None:
        from gateway.tools.demo.timeline import Timeline

        self.gw, self.sim, self.frames, self.args, self.terminal = gw, sim, frames, args, terminal
        self.origin, self.slots = sim.spec.start_s, sim.n_cycles
        self.timeline = Timeline(gw, self.slots)
        self.realtime: Any = None
        self.calibration: Any = None
        self.sent: list[bytes] = []  # the output frames the gateway sent, in order
        self.heard: list[bytes] = []  # those the listener heard on the bus
        self.loop: Any = None
        self.player: Any = None
        #: CPU seconds each part used during the run (thread time, robust to load)
        self.cpu: dict[str, float] = {}
        self.blame: Any = None  # the likely cause, when the run missed real time
        self.send_margin: Any = None  # per slot: its frames' least time before the deadline

    def run(self) -> int:
        import can
        import numpy as np

        from gateway.canbus.bus import GatewayBus
        from gateway.canbus.clock import Clock
        from gateway.daemon.loop import Loop
        from gateway.daemon.rt import set_slice, set_timer_slack
        from gateway.tools.demo.calibrate import CYCLES, calibrate
        from gateway.tools.demo.machine import Sampler
        from gateway.tools.demo.timeline import check_real_time, expected_inputs
        from gateway.tools.demo.view import LogFeed, Progress, render
        from gateway.tools.play import Pacer, Player

        gw, args, terminal, slots = self.gw, self.args, self.terminal, self.slots
        period = gw.settings.period_s
        err = terminal.stream
        until = self.origin + CYCLES * period
        self.calibration = calibrate(
            gw.config, [f for f in self.frames if f[1] < until], self.origin, mode=args.mode
        )
        terminal.note(self.calibration.statement(args.speed))
        warning = self.calibration.warning(args.speed)
        if warning:
            terminal.note(f"warning: {warning}")
        # gc.freeze() at the start, as the daemon can: the frames made before are never
        # scanned again, so no full collection lands in a cycle
        gw.settings = dataclasses.replace(gw.settings, freeze_gc=True)
        clock = Clock.scaled(args.speed)  # scenario seconds: the clock owns the speed
        bus = gw.open_bus(clock)
        channel = gw.config.bus.channel
        timeline = self.timeline

        cpu = self.cpu
        cpu["record"] = 0.0

        def after_slot(loop: Any) -> None:
            step = loop.last_step
            if step is not None and step.slot == loop.stepper.slot and step.slot < slots:
                mark = time.thread_time()
                timeline.record(step, loop.pipeline)
                self.sent.extend(bytes(f.data) for f in step.result.frames)
                cpu["record"] += time.thread_time() - mark

        def timed(part: str, work: Any) -> Any:
            def body() -> None:
                mark = time.thread_time()
                try:
                    work()
                finally:
                    cpu[part] = time.thread_time() - mark

            return body

        self.loop = loop = Loop.of(gw, bus, clock=clock, after_slot=after_slot)
        # one node beside the gateway's, as a bench PC with one CAN interface: the
        # sensors send on it and the listener reads the gateway's outputs from it (a
        # virtual bus copies each frame to every other node: two nodes, not three, and
        # no listener thread woken by every sensor frame; the view's thread takes the
        # heard frames off the queue at each refresh)
        bench = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        sensor_bus = GatewayBus(
            lambda: bench, bench, name=f"virtual:{channel} (sensors)", clock=clock
        )
        pacer = Pacer(1.0, clock=clock.now, sleep=lambda s: time.sleep(clock.real_seconds(s)))
        # per slot, the least time from the send of one of its frames to its deadline (loop
        # clock): which of the two was late, the sensors or the loop, when a cycle is stale
        self.send_margin = margin = np.full(slots, np.inf)
        origin, now_of = self.origin, clock.now

        def sent(msg: Any, t: float) -> None:
            k = int((t - origin) // period)
            if 0 <= k < slots:
                left = (loop.started_at or 0.0) + (k + 1) * period - now_of()
                if left < margin[k]:
                    margin[k] = left

        self.player = player = Player(sensor_bus, pacer, on_sent=sent)

        def sensors() -> None:
            # the sensors' wake-ups as the loop's: no timer slack (Linux adds 50 us); and a
            # short scheduler slice: their sends, 0.1 ms a slot, are run sooner when they
            # wake among other processes (the loop's 0.5 ms cycle would be cut, holding the
            # interpreter lock: docs/benchmarks.md)
            set_timer_slack()
            set_slice()
            if not loop.running.wait(30.0):
                return
            pacer.wall0, pacer.t0 = loop.started_at, self.origin  # phase-locked to the slots
            player.play((msg, t, 0) for msg, t in self.frames)

        out_ids = {
            gw.db.get_message_by_name(v.output.message).frame_id for v in gw.config.variables
        }
        cpu["listener"] = 0.0

        def listen() -> None:
            """The output frames on the bench node's queue since the last call."""
            mark = time.thread_time()
            msg = bench.recv(0.0)
            while msg is not None:
                if msg.arbitration_id in out_ids:
                    self.heard.append(bytes(msg.data))
                msg = bench.recv(0.0)
            cpu["listener"] += time.thread_time() - mark

        threads = {
            "loop": threading.Thread(
                target=timed("loop", lambda: loop.run(slots * period)), name="demo-loop"
            ),
            "sensors": threading.Thread(
                target=timed("player", sensors), name="demo-sensors", daemon=True
            ),
        }
        feed = LogFeed(timeline)
        self.sampler = sampler = Sampler(clock.now)
        code = 0
        started = time.monotonic()
        view_mark, process_mark = time.thread_time(), time.process_time()
        sampler.start()
        for thread in threads.values():
            thread.start()
        try:
            while threads["loop"].is_alive():
                threads["loop"].join(REFRESH_S)
                sampler.sample()
                listen()
                if args.no_live:
                    continue
                if terminal.tty:
                    cycle = timeline.latest
                    if cycle is not None:
                        st = loop.stats
                        progress = Progress(args.speed, slots, st.missed_deadlines, st.late_cycles)
                        width = _width(err)
                        terminal.draw(render(cycle, timeline, width, progress), width)
                else:
                    for line in feed.lines():
                        terminal.note(line)
        except KeyboardInterrupt:
            terminal.note("interrupted: the summary covers the cycles played so far")
            code = 130
        finally:
            loop.request_stop()
            cpu["view"] = time.thread_time() - view_mark - cpu["listener"]
            threads["loop"].join()
            wall = time.monotonic() - started
            player.request_stop()
            threads["sensors"].join(5.0)
            listen()  # a virtual send is on the queue when it returns: the last outputs
            sampler.sample()
            for b in (bus, sensor_bus):
                b.shutdown()
            cpu["process"] = time.process_time() - process_mark
            cpu["loop"] = cpu.get("loop", 0.0) - cpu["record"]
        if not args.no_live:
            if terminal.tty and timeline.latest is not None:
                st = loop.stats
                width = _width(err)
                terminal.draw(
                    render(
                        timeline.latest,
                        timeline,
                        width,
                        Progress(args.speed, slots, st.missed_deadlines, st.late_cycles),
                    ),
                    width,
                )
            elif not terminal.tty:
                for line in feed.lines():
                    terminal.note(line)
        expected = expected_inputs(gw, self.frames, self.origin, slots)
        self.realtime = check_real_time(
            timeline,
            expected,
            speed=args.speed,
            stats=loop.stats,
            timeouts=loop.pipeline.stats.timeouts,
            wall_s=wall,
            upto=loop.stepper.slot,  # the slots it reached (all, unless interrupted)
            send_margin=self.send_margin / args.speed,
            send_late_s=player.stats.max_late_s / args.speed,  # the pacer's: loop clock
        )
        if not self.realtime.kept:
            self.blame = self._blame(sampler)
        sampler.close()
        return code

    def _blame(self, sampler: Any) -> Any:
        """The likely cause of the cycles not kept, from the samples around them."""
        from gateway.tools.demo.machine import attribute, load_average, p99

        rt, loop = self.realtime, self.loop
        period, t0 = self.gw.settings.period_s, loop.started_at or 0.0
        # a slot not kept: from its start to half a period after its deadline (its
        # frames, and the next slot's, were due then); an overrun: its whole slot
        spans = [(t0 + k * period, t0 + (k + 1.5) * period) for k in rt.skipped + rt.stale]
        spans += [(i.deadline - period, i.end) for i in loop.stats.incidents if i.kind == "overrun"]
        return attribute(
            sampler.samples,
            spans,
            cycles=rt.off,
            cpus=sampler.cpus,
            loop_cpu_s=p99(list(loop.stats.cpu_s)),
            budget_s=period / self.args.speed / 2,
            busiest=sampler.busiest(),
            load=load_average(),
        )

    def counters(self) -> dict[str, Any]:
        st = self.loop.stats
        same = self.heard == self.sent
        heard = f"{len(self.heard)} of them heard on the bus by a listener" + (
            ", each equal to the frame sent" if same else ", NOT all equal to the frames sent"
        )
        return {
            "cycles voted": st.steps,
            "sensor frames in": st.frames_in,
            f"output frames out ({heard})": st.frames_out,
            "status frames": st.status_frames,
            "overruns": st.overruns,
            "deadlines skipped": st.missed_deadlines,
            "late wake-ups": st.late_cycles,
            "sensor frames sent late": self.player.stats.late,
        }
