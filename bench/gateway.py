"""Benchmark of the gateway loop: cycle lateness, frame -> output latency, overruns, CPU.

    python bench/gateway.py                    # 60 s per case, all cases
    python bench/gateway.py --duration 10      # quick
    python bench/gateway.py --only inproc      # (a) only; --only multicast: (b) only

Cases: 100 Hz, 1 and 16 voted variables, timer and frame-triggered mode, over

(a) python-can's ``virtual`` bus in one process (simulated sensors in a thread);
(b) python-can's ``udp_multicast`` bus across two processes (gateway here, the
    sensors in a child process), inside a network namespace this script creates
    (it re-executes itself under ``unshare -n``, brings up ``lo`` with multicast
    and routes 224.0.0.0/4 to it). It refuses to run (b) outside a fresh
    namespace: multicast in the default namespace would leave the machine.

Lateness: wake-up at the deadline minus the deadline. Latency: arrival of the
last sensor frame voted -> the output frame sent (the gateway's own time; both
on the monotonic clock). CPU: the loop thread's CPU time per cycle. Targets
(issue 3): lateness p99 <= 0.3 ms, frame-triggered latency p99 <= 0.25 ms in
one process, no overrun.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
BENCH16 = ROOT / "tests" / "fixtures" / "bench16.yaml"
GROUP = "239.74.163.2"  # python-can's default IPv4 group, used only inside our namespace
SENSOR_PHASE = 0.3  # sensors send this far into each period

TARGET_LATENESS_P99 = 0.3e-3
TARGET_LATENCY_P99 = 0.25e-3


def load(nvars: int) -> tuple[Any, Any]:
    """The 1-variable embedded demo config or the 16-variable bench fixture, with its DBC."""
    from gateway.config import default_config, load_config
    from gateway.dbc import load_checked

    if nvars == 1:
        config = default_config()
    elif nvars == 16:
        if not BENCH16.is_file():
            raise SystemExit(f"error: {BENCH16} is missing (generate it: python dbc/generate.py)")
        config = load_config(BENCH16)
    else:
        raise SystemExit(f"error: --variables takes 1 or 16 (got {nvars})")
    db, _ = load_checked(config)
    return config, db


def steady_values(config: Any) -> list[list[float]]:
    """Four agreeing samples per variable, in the middle of its range."""
    rows = []
    for var in config.variables:
        lo, hi = var.params.range.lower, var.params.range.upper
        mid, span = (lo + hi) / 2.0, hi - lo
        rows.append([mid + span * d for d in (0.001, -0.001, 0.0005, -0.0005)])
    return rows


class SensorSender:
    """Sends every variable's four sensor frames each period on absolute deadlines."""

    def __init__(self, config: Any, db: Any, bus: Any) -> None:
        from gateway.codec import InputEncoder

        self.config, self.bus = config, bus
        self.encoder = InputEncoder(config, db)
        self.values = steady_values(config)
        self.stop = threading.Event()
        self.sent = 0

    def run(self, duration: float, start: float | None = None) -> None:
        period = 1.0 / self.config.rate_hz
        nxt = (start or time.monotonic()) + SENSOR_PHASE * period
        end = nxt + duration
        ok = (True, True, True, True)
        while not self.stop.is_set() and nxt < end:
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for v in range(len(self.config.variables)):
                for frame in self.encoder.encode(v, self.values[v], ok):
                    self.bus.send(frame)
                    self.sent += 1
            nxt += period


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
            f"{int(s['overruns']):>4} {int(s['late_cycles']):>5} {int(s['steps']):>6}   "
            f"{ms('cpu_p50')} {ms('cpu_p99')}"
        )


HEADER = (
    f"{'case':<10} {'var':>3} {'mode':<6} "
    f"{'lateness p50/p99/max (ms)':<22}   {'latency p50/p99/max (ms)':<21}   "
    f"{'over':>4} {'late':>5} {'cycles':>6}   cpu/cycle p50/p99 (ms)"
)


def run_gateway(
    config: Any, db: Any, mode: str, duration: float, bus_open: Any
) -> dict[str, float]:
    """One gateway loop over ``bus_open(filters)``; returns its summary and counters."""
    from gateway.loop import Loop, LoopSettings, names_of
    from gateway.pipeline import Pipeline

    pipeline = Pipeline(config, db)
    bus = bus_open(pipeline.can_filters())
    loop = Loop(pipeline, bus, LoopSettings(config.rate_hz, mode), names=names_of(config))
    warmup = 0.5  # imports, first numpy calls, caches: not what a cycle costs
    stats = loop.run(duration + warmup)
    bus.shutdown()
    n = round(warmup * config.rate_hz)
    for name in ("lateness_s", "latency_s", "cpu_s"):
        values = list(getattr(stats, name))[n:]
        getattr(stats, name).clear()
        getattr(stats, name).extend(values)
    out: dict[str, float] = dict(stats.summary())
    out.update({k: float(v) for k, v in stats.counters().items()})
    out["send_dropped"] = float(bus.stats.send_dropped)
    out["rejected"] = float(pipeline.stats.rejected)
    return out


# ------------------------------------------------------------------ (a) one process


def inproc(nvars: int, mode: str, duration: float) -> Result:
    import can

    from gateway.bus import GatewayBus

    config, db = load(nvars)
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    sensor_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    sender = SensorSender(config, db, sensor_bus)
    thread = threading.Thread(target=sender.run, args=(duration + 1.0,), daemon=True)
    thread.start()

    def bus_open(filters: list[dict[str, Any]]) -> GatewayBus:
        return GatewayBus.open("virtual", channel, can_filters=filters)

    try:
        stats = run_gateway(config, db, mode, duration, bus_open)
    finally:
        sender.stop.set()
        thread.join(2.0)
        sensor_bus.shutdown()
    return Result("virtual", mode, nvars, stats)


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
    from gateway.bus import open_bus

    config, db = load(args.variables_one)
    bus = open_bus("udp_multicast", GROUP, options={"port": args.port})
    sender = SensorSender(config, db, bus)
    try:
        sender.run(args.duration)
    finally:
        bus.shutdown()
    return 0


def multicast(nvars: int, mode: str, duration: float, port: int) -> Result:
    from gateway.bus import GatewayBus

    config, db = load(nvars)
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
    )

    def bus_open(filters: list[dict[str, Any]]) -> GatewayBus:
        return GatewayBus.open("udp_multicast", GROUP, options={"port": port}, can_filters=filters)

    try:
        stats = run_gateway(config, db, mode, duration, bus_open)
    finally:
        child.terminate()
        child.wait(5.0)
    return Result("multicast", mode, nvars, stats)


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
    p.add_argument("--json", action="store_true", help="also print the results as JSON")
    p.add_argument("--_netns", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--_sensors", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--variables-one", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--port", type=int, default=43114, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if not args.duration > 0:
        p.error("--duration must be positive")
    sys.path.insert(0, str(ROOT))
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args._sensors:
        return sensors_process(args)
    if args.rt:
        from gateway import rt

        rt.apply(priority=args.rt, lock=True)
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
    if args.only in (None, "multicast"):
        print(
            f"(b) udp_multicast across processes in a new network namespace, "
            f"{len(args.variables) * len(args.modes)} cases ...",
            file=sys.stderr,
            flush=True,
        )
        results.extend(run_multicast(args))

    print(
        f"\n100 Hz, {args.duration:g} s per case" + (f", SCHED_FIFO {args.rt}" if args.rt else "")
    )
    print(HEADER)
    print("-" * len(HEADER))
    for r in results:
        print(r.row())
    print()
    for r in results:
        s = r.stats
        misses = []
        if s["lateness_p99"] > TARGET_LATENESS_P99:
            misses.append(f"lateness p99 {s['lateness_p99'] * 1e3:.3f} ms > 0.3 ms")
        if r.case == "virtual" and r.mode == "frame" and s["latency_p99"] > TARGET_LATENCY_P99:
            misses.append(f"latency p99 {s['latency_p99'] * 1e3:.3f} ms > 0.25 ms")
        if s["overruns"]:
            misses.append(f"{int(s['overruns'])} overruns")
        verdict = "meets the targets" if not misses else "MISSES: " + "; ".join(misses)
        print(f"{r.case:<10} {r.nvars:>3} {r.mode:<6} {verdict}")
    if args.json:
        print(json.dumps([r.__dict__ for r in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
