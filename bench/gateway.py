"""Benchmark of the gateway loop: cycle lateness, frame -> output latency, overruns, CPU.

    python bench/gateway.py                    # 60 s per case, all cases
    python bench/gateway.py --duration 10      # quick
    python bench/gateway.py --only inproc      # (a) only; --only multicast: (b) only
    python bench/gateway.py --rt 50 --cpu-latency 0 --floor   # as docs/benchmarks.md

Cases: 100 Hz, 1 and 16 voted variables, timer and frame-triggered mode, over

(a) python-can's ``virtual`` bus in one process (the simulator's steady sensors,
    played by ``quadvote play``'s player in a thread, phase-locked to the slots);
(b) python-can's ``udp_multicast`` bus across two processes (gateway here, the
    sensors in a child process), inside a network namespace this script creates
    (it re-executes itself under ``unshare -n``, brings up ``lo`` with multicast
    and routes 224.0.0.0/4 to it). It refuses to run (b) outside a fresh
    namespace: multicast in the default namespace would leave the machine.

With ``--capacity``, (c): across processes as in (b), 16 variables at 100 Hz in
timer mode, a child floods the 64 watched sensor ids (steady values, evenly
spread in 1 ms chunks) at rising rates, as multiples of a saturated 1 Mbit/s
classic CAN bus (about 8,000 frames/s); per rate: missed cycles, cycles that
stepped with a backlog, frames shed. The capacity is the highest rate decoded
whole with no missed cycle; above it the loop must still miss no cycle
(it sheds the excess).

With ``--buses``, (d): the loop's CPU per cycle on one virtual bus and on two
redundant ones (config ``bus:`` a list, every sensor on both: twice the frames, one
``select`` over both buses' descriptors, a reader thread per virtual bus), 1 variable
at 100 Hz in timer mode, each case run twice alternately; the loop thread's CPU
(``thread_time``) and the whole process's (the reader threads and the sensors'
player included) per cycle, medians, and the two-bus/one-bus ratios.

With ``--floor``, (a) also runs in frame mode with the voter's output cached
(:class:`CachedBank`): the latency of everything but the voter step.

Each case runs next to a watcher process (:class:`HostWatch`) that samples the
VM's steal time and its own stalls; every late cycle and overrun is matched
against them, so the table says how many of them the host caused.

Lateness: wake-up at the deadline minus the deadline. Latency: arrival of the
last sensor frame voted -> the output frame sent (the gateway's own time; both
on the monotonic clock). CPU: the loop thread's CPU time per cycle. Targets
(issue 3): lateness p99 <= 0.3 ms, frame-triggered latency p99 <= 0.25 ms in
one process, no overrun.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

ROOT = Path(__file__).resolve().parent.parent
BENCH16 = ROOT / "tests" / "fixtures" / "bench16.yaml"
GROUP = "239.74.163.2"  # python-can's default IPv4 group, used only inside our namespace
SENSOR_PHASE = 0.3  # sensors send this far into each period

TARGET_LATENESS_P99 = 0.3e-3
TARGET_LATENCY_P99 = 0.25e-3


def load(nvars: int, mode: str | None = None) -> Any:
    """The 1-variable embedded demo config or the 16-variable bench fixture, built
    (:class:`gateway.daemon.builder.Gateway`)."""
    from gateway.daemon.builder import build
    from gateway.files.config import default_config, load_config

    if nvars == 1:
        config = default_config()
    elif nvars == 16:
        if not BENCH16.is_file():
            raise SystemExit(f"error: {BENCH16} is missing (generate it: python dbc/generate.py)")
        config = load_config(BENCH16)
    else:
        raise SystemExit(f"error: --variables takes 1 or 16 (got {nvars})")
    return build(config, mode=mode)


def steady_values(config: Any) -> list[list[float]]:
    """Four agreeing samples per variable, in the middle of its range."""
    rows = []
    for var in config.variables:
        lo, hi = var.params.range.lower, var.params.range.upper
        mid, span = (lo + hi) / 2.0, hi - lo
        rows.append([mid + span * d for d in (0.001, -0.001, 0.0005, -0.0005)])
    return rows


def steady_scenario(config: Any) -> Any:
    """The simulator's scenario of steady sensors (:func:`steady_values`), all valid, one
    second long (the sender loops it), each cycle's frames SENSOR_PHASE into the cycle."""
    from gateway.tools.simulate import parse_scenario

    variables = {}
    for var, values in zip(config.variables, steady_values(config)):
        variables[var.name] = {
            "truth": {"kind": "constant", "value": sum(values) / 4},
            "sensors": [{"value": {"kind": "constant", "value": x}} for x in values],
        }
    data = {"duration_s": 1.0, "phase_s": SENSOR_PHASE / config.rate_hz, "variables": variables}
    return parse_scenario(data, "<bench: steady sensors>", ROOT)


class SensorSender:
    """The simulator's frames of steady sensors, sent on the loop's slot grid.

    One second of the scenario is simulated (and encoded) before the run; the player
    of ``quadvote play`` (:class:`gateway.tools.play.Player`) loops it on its own grid
    (:func:`gateway.tools.play.timeline`), each frame at an absolute deadline from the
    origin, so the sender does the same work per cycle as a sensor does: sends.
    """

    def __init__(self, config: Any, db: Any, bus: Any) -> None:
        from gateway.tools.play import Pacer, Player
        from gateway.tools.simulate import Simulation

        self.config = config
        sim = Simulation(steady_scenario(config), config, db)
        self.frames = list(sim.frames())
        self.t0 = sim.spec.start_s
        self.span = sim.n_cycles / sim.rate_hz
        self.pacer = Pacer()
        self.player = Player(bus, self.pacer)

    @property
    def sent(self) -> int:
        return self.player.stats.sent

    def stop(self) -> None:
        self.player.request_stop()

    def run(self, duration: float, start: float | None = None) -> None:
        from gateway.tools.play import timeline

        period = 1.0 / self.config.rate_hz
        origin = start or time.monotonic()
        now = time.monotonic()
        if origin + SENSOR_PHASE * period < now:  # an origin in the past: the next slot, no burst
            origin += math.ceil((now - origin - SENSOR_PHASE * period) / period) * period
        self.pacer.wall0, self.pacer.t0 = origin, self.t0
        loops = math.ceil(duration / self.span)
        self.player.play(timeline(lambda: iter(self.frames), loops))


@dataclass
class Result:
    case: str
    mode: str
    nvars: int
    stats: dict[str, float]

    def row(self) -> str:
        s = self.stats

        def ms(key: str) -> str:
            v = s.get(key)
            return "   -  " if v is None or v != v else f"{v * 1e3:6.3f}"

        return (
            f"{self.case:<10} {self.nvars:>3} {self.mode:<6} "
            f"{ms('lateness_p50')} {ms('lateness_p99')} {ms('lateness_max')}   "
            f"{ms('latency_p50')} {ms('latency_p99')} {ms('latency_max')}   "
            f"{self.counted('overruns'):>7} {self.counted('late'):>7} {int(s['steps']):>6}   "
            f"{ms('cpu_p50')} {ms('cpu_p99')}   {s.get('steal_s', math.nan):6.3f}"
        )

    def counted(self, name: str) -> str:
        """``n/h``: n incidents, h of them during host steal time or a VM stall."""
        s = self.stats
        n = int(s["overruns" if name == "overruns" else "late_cycles"])
        h = s.get(f"{name}_host", math.nan)
        return f"{n}" if h != h else f"{n}/{int(h)}"


HEADER = (
    f"{'case':<10} {'var':>3} {'mode':<6} "
    f"{'lateness p50/p99/max (ms)':<22}   {'latency p50/p99/max (ms)':<21}   "
    f"{'over/h':>7} {'late/h':>7} {'cycles':>6}   cpu p50/p99 (ms)   steal (s)"
)
LEGEND = (
    "over/h, late/h: overruns and late cycles / how many of them coincide with host\n"
    "steal time or a stall of a watcher process (bench/gateway.py: HostWatch)"
)


# ------------------------------------------------------------------ host stalls

WATCH_INTERVAL_S = 0.002
WATCH_GAP_S = 0.003


def watch_process(duration: float) -> int:
    """The child that watches the host: prints one JSON line of what it saw.

    Every 2 ms it reads the guest's steal time (``/proc/stat``, the time the
    hypervisor ran something else while a vCPU of this VM wanted to run) and
    notes each rise, as (previous sample, this sample, ticks), and each gap of more
    than 3 ms in its own sampling, as (before, after): an interval in which this
    process did not run either.
    """
    import os
    import signal

    stop = [False]
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__(0, True))
    hz = os.sysconf("SC_CLK_TCK")

    fd = os.open("/proc/stat", os.O_RDONLY)  # pread on a kept descriptor: about 2 µs

    def steal() -> int:
        return int(os.pread(fd, 256, 0).split(b"\n", 1)[0].split()[8])

    rises: list[tuple[float, float, int]] = []
    gaps: list[tuple[float, float]] = []
    prev_t, prev_s = time.monotonic(), steal()
    end = prev_t + duration
    while not stop[0] and prev_t < end:
        time.sleep(WATCH_INTERVAL_S)
        t, st = time.monotonic(), steal()
        if st != prev_s:
            rises.append((prev_t, t, st - prev_s))
        if t - prev_t > WATCH_GAP_S:
            gaps.append((prev_t, t))
        prev_t, prev_s = t, st
    print(json.dumps({"hz": hz, "rises": rises, "gaps": gaps}), flush=True)
    return 0


class HostWatch:
    """Runs :func:`watch_process` next to a case; tells which incidents the host caused."""

    def __init__(self, duration: float) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--_watch", "--duration", str(duration)],
            stdout=subprocess.PIPE,
            text=True,
        )
        self.rises: list[tuple[float, float, int]] = []
        self.gaps: list[tuple[float, float]] = []
        self.hz = 100

    def finish(self) -> None:
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=10)
        if out.strip():
            d = json.loads(out.strip().splitlines()[-1])
            self.hz, self.rises, self.gaps = d["hz"], d["rises"], d["gaps"]

    def steal_s(self) -> float:
        return sum(r[2] for r in self.rises) / self.hz

    def explains(self, start: float, end: float) -> bool:
        """Host steal time or a stall of the watcher overlapping [start, end]."""
        slack = 2 * WATCH_INTERVAL_S
        spans = [(a, b) for a, b, _ in self.rises] + list(self.gaps)
        return any(a <= end + slack and b >= start - slack for a, b in spans)


def attribute(stats: Any, watch: HostWatch | None, period: float) -> dict[str, float]:
    """How many late cycles and overruns coincide with host steal time or a VM stall."""
    out = {"overruns_host": math.nan, "late_host": math.nan, "steal_s": math.nan}
    if watch is None:
        return out
    over = [i for i in stats.incidents if i.kind == "overrun"]
    late = [i for i in stats.incidents if i.kind == "late"]
    # an overrun's slot began a period before the deadline it missed
    out["overruns_host"] = float(sum(watch.explains(i.deadline - period, i.end) for i in over))
    out["late_host"] = float(sum(watch.explains(i.deadline, i.end) for i in late))
    out["steal_s"] = watch.steal_s()
    return out


class CachedBank:
    """The voter bank with its cost taken out, for the *floor* case.

    It steps the real bank for the first ``real_steps`` cycles (so the outputs are
    what the voter says of steady sensors), then returns the last output again:
    everything around the voter (receive, decode, timeouts, encode, events, sends)
    still runs, so the latency measured is the gateway's own floor on this machine.
    """

    def __init__(self, bank: Any, real_steps: int = 100) -> None:
        self.bank, self.lanes, self.left, self.out = bank, bank.lanes, real_steps, None

    @property
    def state(self) -> Any:
        return self.bank.state

    def step(self, values: Any, validities: Any, reset: Any) -> Any:
        if self.left > 0 or self.out is None:
            self.left -= 1
            self.out = self.bank.step(values, validities, reset)
        return self.out


def run_gateway(
    gw: Any,
    duration: float,
    bus_config: Any,
    on_loop: Any = None,
    floor: bool = False,
) -> dict[str, float]:
    """One gateway loop (``gw``: a built gateway) on ``bus_config``; returns its summary
    and counters.

    ``on_loop(loop)`` is called before the loop starts (the in-process sensors use it
    to lock their phase to the loop's slot grid)."""
    from gateway.canbus.bus import GatewayBus
    from gateway.daemon.loop import Loop

    config, pipeline, settings = gw.config, gw.pipeline, gw.settings
    if floor:  # the same lanes, the same parameters: only the step is cached
        pipeline.bank = CachedBank(pipeline.bank)
    bus = GatewayBus.open(bus_config, pipeline.can_filters())
    loop = Loop.of(gw, bus)  # freeze_gc on, as the daemon runs
    if on_loop is not None:
        on_loop(loop)
    warmup = 0.5  # imports, first numpy calls, caches: not what a cycle costs
    watch = HostWatch(duration + warmup + 5.0) if Path("/proc/stat").is_file() else None
    try:
        stats = loop.run(duration + warmup)
    finally:
        bus.shutdown()
        if watch is not None:
            watch.finish()
    n = round(warmup * config.rate_hz)
    for name in ("lateness_s", "latency_s", "cpu_s"):
        values = list(getattr(stats, name))[n:]
        getattr(stats, name).clear()
        getattr(stats, name).extend(values)
    out: dict[str, float] = dict(stats.summary())
    out.update({k: float(v) for k, v in stats.counters().items()})
    out.update(attribute(stats, watch, settings.period_s))
    out["send_dropped"] = float(bus.stats.send_dropped)
    out["rejected"] = float(pipeline.stats.rejected)
    out["bus_shed"] = float(bus.stats.shed)
    out["bus_backlog_slots"] = float(bus.stats.backlog_slots)
    return out


# ------------------------------------------------------------------ (a) one process


def inproc(nvars: int, mode: str, duration: float, floor: bool = False) -> Result:
    from gateway.canbus.bus import GatewayBus
    from gateway.files.config import BusConfig

    gw = load(nvars, mode)
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    sensor_bus = GatewayBus(
        lambda: can.Bus(interface="virtual", channel=channel, receive_own_messages=False),
        name=f"virtual:{channel} (sensors)",
    )
    sender = SensorSender(gw.config, gw.db, sensor_bus)

    def start_sensors(loop: Any) -> None:
        """Sensors at a fixed phase of the loop's slots (one process shares one GIL:
        a burst of sends at an arbitrary phase could sit on the loop's deadline)."""

        def run() -> None:
            loop.running.wait(10.0)
            sender.run(duration + 1.0, start=loop.started_at)

        threading.Thread(target=run, daemon=True).start()

    try:
        stats = run_gateway(
            gw, duration, BusConfig("virtual", channel), on_loop=start_sensors, floor=floor
        )
    finally:
        sender.stop()
        time.sleep(0.05)  # the sender's last sleep ends; its bus may then close
        sensor_bus.shutdown()
    return Result("floor" if floor else "virtual", mode, nvars, stats)


# ------------------------------------------------------------------ (d) one bus or two


def buses_case(n_buses: int, duration: float) -> dict[str, float]:
    """The loop on ``n_buses`` virtual buses, the sensors on every bus (see (d))."""
    import statistics

    sys.path.insert(0, str(ROOT / "tests"))
    from kit.dual import DualSensors, make_dual_rig
    from kit.live import Sensors, make_rig

    if n_buses == 2:
        rig: Any = make_dual_rig("timer")
        loop, bus = rig.loop, rig.buses
        sensors: Any = DualSensors(rig)
    else:
        rig = make_rig("timer")
        loop, bus = rig.loop, rig.bus
        sensors = Sensors(rig)
    sensors.start()
    cpu0 = time.process_time()
    try:
        stats = loop.run(duration)
    finally:
        cpu1 = time.process_time()
        sensors.stop()
        bus.shutdown()
    steps = max(stats.steps, 1)
    late = sorted(stats.lateness_s)
    return {
        "cpu_loop_p50_us": statistics.median(stats.cpu_s) * 1e6,
        "cpu_process_per_cycle_us": (cpu1 - cpu0) / steps * 1e6,
        "lateness_p99_ms": late[int(0.99 * (len(late) - 1))] * 1e3 if late else math.nan,
        "frames_in": float(stats.frames_in),
        "steps": float(stats.steps),
        "missed": float(stats.missed_deadlines),
    }


def run_buses(duration: float) -> int:
    import statistics

    runs: dict[int, list[dict[str, float]]] = {1: [], 2: []}
    for k in range(2):
        for n in (1, 2):
            print(f"(d) {n} bus(es), run {k + 1} of 2, {duration:g} s ...", file=sys.stderr)
            runs[n].append(buses_case(n, duration))
    med = {
        n: {key: statistics.median(r[key] for r in rs) for key in rs[0]} for n, rs in runs.items()
    }
    print(f"\n(d) 1 variable, 100 Hz, timer mode, {duration:g} s per run, medians of 2 runs")
    print("buses  frames/cycle  loop CPU p50/cycle  process CPU/cycle  lateness p99  missed")
    for n, m in med.items():
        print(
            f"{n:>5}  {m['frames_in'] / max(m['steps'], 1):>12.1f}  "
            f"{m['cpu_loop_p50_us']:>15.1f} us  {m['cpu_process_per_cycle_us']:>14.1f} us  "
            f"{m['lateness_p99_ms']:>9.3f} ms  {m['missed']:>6.0f}"
        )
    loop_x = med[2]["cpu_loop_p50_us"] / med[1]["cpu_loop_p50_us"]
    proc_x = med[2]["cpu_process_per_cycle_us"] / med[1]["cpu_process_per_cycle_us"]
    print(f"two buses / one: loop CPU x{loop_x:.2f}, process CPU x{proc_x:.2f}")
    return 0


# ------------------------------------------------------------------ (b) two processes


def fresh_namespace() -> bool:
    """Inside a new network namespace: only ``lo`` exists."""
    import socket

    try:  # if_nameindex asks the kernel for this namespace (/sys/class/net may be the host's)
        return [name for _, name in socket.if_nameindex()] == ["lo"]
    except OSError:
        return False


def setup_loopback_multicast() -> None:
    for cmd in (
        ["ip", "link", "set", "lo", "up"],
        ["ip", "link", "set", "lo", "multicast", "on"],
        ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"],
    ):
        subprocess.run(cmd, check=True, capture_output=True, text=True)


def sensors_process(args: argparse.Namespace) -> int:
    """The child of (b): sends the sensor frames over udp_multicast."""
    from gateway.canbus.bus import GatewayBus

    gw = load(args.variables_one)
    bus = GatewayBus.open(multicast_bus(args.port))
    sender = SensorSender(gw.config, gw.db, bus)
    # the parent writes its loop's slot origin (CLOCK_MONOTONIC is machine-wide)
    line = sys.stdin.readline().strip()
    try:
        sender.run(args.duration, start=float(line) if line else None)
    finally:
        bus.shutdown()
    return 0


def multicast_bus(port: int) -> Any:
    """The bus section of (b): python-can's udp_multicast on our group and ``port``."""
    from types import MappingProxyType

    from gateway.files.config import BusConfig

    return BusConfig("udp_multicast", GROUP, options=MappingProxyType({"port": port}))


def multicast(nvars: int, mode: str, duration: float, port: int) -> Result:
    gw = load(nvars, mode)
    child = subprocess.Popen(
        [
            sys.executable,
            __file__,
            "--_sensors",
            "--variables-one",
            str(nvars),
            "--port",
            str(port),
            "--duration",
            str(duration + 1.5),
        ],
        stdin=subprocess.PIPE,
        text=True,
    )

    def start_sensors(loop: Any) -> None:
        """The child's sensors at the same phase of the slots as in (a)."""

        def tell() -> None:
            loop.running.wait(10.0)
            assert child.stdin is not None
            child.stdin.write(f"{loop.started_at!r}\n")
            child.stdin.close()

        threading.Thread(target=tell, daemon=True).start()

    try:
        stats = run_gateway(gw, duration, multicast_bus(port), on_loop=start_sensors)
    finally:
        child.terminate()
        child.wait(5.0)
    return Result("multicast", mode, nvars, stats)


#: a saturated 1 Mbit/s classic CAN bus: 8-byte frames of ~125 bits with stuffing
CAN_1M_FRAMES_S = 8000
CAPACITY_MULTIPLES = (0.5, 1, 2, 3, 4, 6, 8)


def flood_process(args: argparse.Namespace) -> int:
    """The child of (c): the 16 variables' sensor frames at ``--rate`` frames/s."""
    from gateway.canbus.bus import open_bus

    gw = load(16)
    bus = open_bus(multicast_bus(args.port))
    from gateway.canbus.codec import InputEncoder

    enc = InputEncoder(gw.config, gw.db)
    values = steady_values(gw.config)
    frames = [f for v in range(16) for f in enc.encode(v, values[v], (True,) * 4)]
    sys.stdin.readline()  # the parent's loop is running
    sent, due, k = 0, 0.0, 0
    start = time.monotonic()
    nxt = start
    while nxt - start < args.duration:
        due += args.rate / 1000.0
        while due >= 1.0:
            bus.send(frames[k % len(frames)])
            k += 1
            sent += 1
            due -= 1.0
        nxt += 0.001
        delay = nxt - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - start
    bus.shutdown()
    print(f"SENT {sent} {elapsed:.3f}", flush=True)
    return 0


def capacity_case(rate: float, duration: float, port: int) -> dict[str, float]:
    gw = load(16, "timer")
    child = subprocess.Popen(
        [sys.executable, __file__, "--_flood", "--rate", str(rate), "--port", str(port),
         "--duration", str(duration)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip

    def start_flood(loop: Any) -> None:
        def tell() -> None:
            loop.running.wait(10.0)
            time.sleep(0.6)  # after the warm-up
            assert child.stdin is not None
            child.stdin.write("go\n")
            child.stdin.flush()  # communicate() closes it

        threading.Thread(target=tell, daemon=True).start()

    try:
        stats = run_gateway(gw, duration + 1.0, multicast_bus(port), on_loop=start_flood)
        out, _ = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
    sent, elapsed = next(line.split()[1:] for line in out.splitlines() if line.startswith("SENT"))
    stats.update(sent=float(sent), sent_rate=float(sent) / float(elapsed), asked=rate)
    return stats


def in_capacity(args: argparse.Namespace) -> int:
    """(c), run under ``unshare -n``: one JSON line per rate."""
    if not fresh_namespace():
        print("error: refusing to use udp_multicast outside a fresh namespace", file=sys.stderr)
        return 2
    setup_loopback_multicast()
    for i, m in enumerate(CAPACITY_MULTIPLES):
        stats = capacity_case(m * CAN_1M_FRAMES_S, args.duration, 43200 + i)
        print("RESULT " + json.dumps(stats), flush=True)
    return 0


def run_capacity(args: argparse.Namespace) -> int:
    unshare = shutil.which("unshare")
    if unshare is None:
        print("(c) skipped: unshare not found", file=sys.stderr)
        return 1
    cmd = [unshare, "-n", sys.executable, __file__, "--_capacity", "--duration", str(args.duration)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    rows = [json.loads(line[7:]) for line in out.stdout.splitlines() if line.startswith("RESULT ")]
    if out.returncode != 0 or not rows:
        err = out.stderr.strip().splitlines()
        print(f"(c) failed: {err[-1] if err else f'exit {out.returncode}'}", file=sys.stderr)
        return 1
    per = f"{args.duration:g} s per rate"
    print(f"\n(c) capacity: 16 variables, 100 Hz timer mode, udp_multicast, {per}")
    print(f"{'asked/s':>8} {'x 1Mbit':>7} {'sent/s':>8} {'decoded/s':>9} {'shed':>7} "
          f"{'backlog':>7} {'missed':>6} {'overruns':>8} {'cycles':>6}")  # fmt: skip
    best = None
    for r in rows:
        decoded = r["frames_in"] / (args.duration + 1.0)
        missed = int(r["missed_deadlines"])
        print(
            f"{r['asked']:8.0f} {r['asked'] / CAN_1M_FRAMES_S:7.1f} {r['sent_rate']:8.0f} "
            f"{decoded:9.0f} {int(r['bus_shed']):7d} {int(r['bus_backlog_slots']):7d} "
            f"{missed:6d} {int(r['overruns']):8d} {int(r['steps']):6d}"
        )
        if missed == 0 and r["bus_shed"] == 0 and r["bus_backlog_slots"] == 0:
            best = r
    if best is None:
        print("capacity: below 0.5 x a saturated 1 Mbit/s bus")
    else:
        print(
            f"capacity: {best['sent_rate']:.0f} watched frames/s decoded whole with no missed "
            f"cycle = {best['sent_rate'] / CAN_1M_FRAMES_S:.1f} x a saturated 1 Mbit/s classic "
            f"CAN bus ({CAN_1M_FRAMES_S} frames/s)"
        )
    worst = max(int(r["missed_deadlines"]) for r in rows)
    print(f"missed cycles at any rate, shedding included: {worst}")
    return 0


def in_namespace(args: argparse.Namespace) -> int:
    """(b), run under ``unshare -n``: prints one JSON line per case."""
    if not fresh_namespace():
        print(
            "error: refusing to use udp_multicast outside a fresh network namespace",
            file=sys.stderr,
        )
        return 2
    setup_loopback_multicast()
    port = 43113
    for nvars in args.variables:
        for mode in args.modes:
            port += 1
            r = multicast(nvars, mode, args.duration, port)
            print(
                "RESULT "
                + json.dumps({"case": r.case, "mode": r.mode, "nvars": r.nvars, "stats": r.stats}),
                flush=True,
            )
    return 0


def run_multicast(args: argparse.Namespace) -> list[Result]:
    unshare = shutil.which("unshare")
    if unshare is None:
        print("(b) skipped: unshare not found", file=sys.stderr)
        return []
    try:
        import msgpack  # noqa: F401  (python-can's udp_multicast needs it)
    except ImportError:
        print(
            "(b) skipped: python-can's udp_multicast needs msgpack (pip install msgpack)",
            file=sys.stderr,
        )
        return []
    cmd = [
        unshare,
        "-n",
        sys.executable,
        __file__,
        "--_netns",
        "--duration",
        str(args.duration),
        "--variables",
        ",".join(map(str, args.variables)),
        "--modes",
        ",".join(args.modes),
    ]
    if args.rt:
        cmd += ["--rt", str(args.rt)]
    if args.cpu_latency is not None:
        cmd += ["--cpu-latency", str(args.cpu_latency)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    results = []
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            d = json.loads(line[7:])
            results.append(Result(d["case"], d["mode"], d["nvars"], d["stats"]))
    if out.returncode != 0:
        err = out.stderr.strip().splitlines()
        print(f"(b) failed: {err[-1] if err else f'exit {out.returncode}'}", file=sys.stderr)
    return results


# ------------------------------------------------------------------ main


def _list(kind: type, choices: tuple[Any, ...]) -> Any:
    def parse(text: str) -> list[Any]:
        items = [kind(x) for x in text.split(",") if x]
        bad = [x for x in items if x not in choices]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"choose from {', '.join(map(str, choices))}")
        return items

    return parse


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="seconds per case (default 60)")
    p.add_argument("--only", choices=("inproc", "multicast"), help="run only (a) or (b)")
    p.add_argument("--variables", type=_list(int, (1, 16)), default=[1, 16])
    p.add_argument("--modes", type=_list(str, ("timer", "frame")), default=["timer", "frame"])
    p.add_argument(
        "--rt",
        type=int,
        default=0,
        metavar="PRIO",
        help="SCHED_FIFO priority and mlockall for the run (needs privileges)",
    )
    p.add_argument(
        "--cpu-latency",
        type=int,
        default=None,
        metavar="US",
        help="hold /dev/cpu_dma_latency at US microseconds (0: CPUs never halt; needs root)",
    )
    p.add_argument(
        "--floor",
        action="store_true",
        help="also run (a) in frame mode with the voter's output cached: the gateway's own "
        "latency floor (everything but the voter step)",
    )
    p.add_argument("--json", action="store_true", help="also print the results as JSON")
    p.add_argument("--_netns", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--_sensors", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--_watch", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--variables-one", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--port", type=int, default=43114, help=argparse.SUPPRESS)
    p.add_argument(
        "--capacity",
        action="store_true",
        help="only (c): the highest watched frame rate run with no missed cycle",
    )
    p.add_argument(
        "--buses",
        action="store_true",
        help="only (d): the loop's CPU per cycle on one bus and on two redundant ones",
    )
    p.add_argument("--_capacity", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--_flood", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--rate", type=float, default=8000.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if not args.duration > 0:
        p.error("--duration must be positive")
    sys.path.insert(0, str(ROOT))
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args._sensors:
        return sensors_process(args)
    if args._flood:
        return flood_process(args)
    if args._capacity:
        return in_capacity(args)
    if args.capacity:
        return run_capacity(args)
    if args.buses:
        return run_buses(args.duration)
    if args._watch:
        return watch_process(args.duration)
    if args.rt or args.cpu_latency is not None:
        from gateway.daemon import rt

        applied = rt.apply(
            priority=args.rt or None, lock=bool(args.rt), cpu_latency_us=args.cpu_latency
        )
        if applied.warnings:
            return 2
    if args._netns:
        return in_namespace(args)

    results: list[Result] = []
    if args.only in (None, "inproc"):
        for nvars in args.variables:
            for mode in args.modes:
                print(
                    f"(a) virtual, {nvars} variables, {mode} mode, {args.duration:g} s ...",
                    file=sys.stderr,
                    flush=True,
                )
                results.append(inproc(nvars, mode, args.duration))
        if args.floor:
            for nvars in args.variables:
                print(
                    f"(a) floor: virtual, {nvars} variables, frame mode, the voter's cost "
                    f"taken out, {args.duration:g} s ...",
                    file=sys.stderr,
                    flush=True,
                )
                results.append(inproc(nvars, "frame", args.duration, floor=True))
    if args.only in (None, "multicast"):
        print(
            f"(b) udp_multicast across processes in a new network namespace, "
            f"{len(args.variables) * len(args.modes)} cases ...",
            file=sys.stderr,
            flush=True,
        )
        results.extend(run_multicast(args))

    setup = f", SCHED_FIFO {args.rt} and mlockall" if args.rt else ""
    if args.cpu_latency is not None:
        setup += f", cpu_dma_latency {args.cpu_latency} us"
    print(f"\n100 Hz, {args.duration:g} s per case{setup}")
    print(HEADER)
    print("-" * len(HEADER))
    for r in results:
        print(r.row())
    print(LEGEND)
    print()
    for r in results:
        s = r.stats
        misses = []
        if s["lateness_p99"] > TARGET_LATENESS_P99:
            misses.append(f"lateness p99 {s['lateness_p99'] * 1e3:.3f} ms > 0.3 ms")
        if r.case == "floor":
            print(
                f"{r.case:<10} {r.nvars:>3} {r.mode:<6} (no target: the voter step cached; "
                f"latency p99 {s['latency_p99'] * 1e3:.3f} ms is the floor of everything else)"
            )
            continue
        if r.case == "virtual" and r.mode == "frame" and s["latency_p99"] > TARGET_LATENCY_P99:
            misses.append(f"latency p99 {s['latency_p99'] * 1e3:.3f} ms > 0.25 ms")
        if s["overruns"]:
            host = s.get("overruns_host", math.nan)
            why = "" if host != host else f" ({int(host)} during host steal or a VM stall)"
            misses.append(f"{int(s['overruns'])} overruns{why}")
        verdict = "meets the targets" if not misses else "MISSES: " + "; ".join(misses)
        print(f"{r.case:<10} {r.nvars:>3} {r.mode:<6} {verdict}")
    if args.json:
        print(json.dumps([r.__dict__ for r in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
