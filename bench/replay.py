"""Replay throughput and memory on generated one-hour logs (docs/benchmarks.md).

For 1 and 16 variables (tests/fixtures/bench16.yaml; the 1-variable config is its
first variable) and for BLF and ASC, a scenario of slowly moving sensors with noise
and a fault every minute is simulated at 100 Hz for ten minutes (``quadvote
simulate``'s engine), and the one-hour log is that log six times over, each copy
shifted by ten minutes (cached under ``--cache``). Then, in the same run:

* the *floor*: python-can's bare ``LogReader`` iteration of the same file, in a
  child process (frames per second);
* ``quadvote replay`` of the file with every output (output log, CSVs, events,
  summary), in a child process: frames per second and peak RSS (the child's own ``getrusage``);
* the target ratios: replay / floor with 16 variables (target >= 0.5), and the peak
  RSS of the one-hour replay / the ten-minute one (target <= 1.10).

``--breakdown`` also times the stages with 16 variables: the readers alone, the
stepping without outputs, and the CPU time per frame of each part of the per-frame
path (the budget docs/benchmarks.md compares with the floor).

``--quick`` uses 2 minutes and 20 seconds instead (a smoke run, not the figures).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
if sys.path and Path(sys.path[0]).resolve() == ROOT / "bench":
    sys.path[0] = str(ROOT)  # bench/gateway.py must not shadow the gateway package
BENCH16 = ROOT / "tests" / "fixtures" / "bench16.yaml"
FLOOR = (
    "import can, sys, time\n"
    "t, c = time.perf_counter(), time.process_time()\n"
    "n = sum(1 for _ in can.LogReader(sys.argv[1]))\n"
    "print(n, time.perf_counter() - t, time.process_time() - c)\n"
)


def config_for(n_vars: int, cache: Path) -> Path:
    """bench16.yaml itself, or a copy with its first ``n_vars`` variables."""
    if n_vars == 16:
        return BENCH16
    data = yaml.safe_load(BENCH16.read_text())
    data["variables"] = data["variables"][:n_vars]
    data["dbc"] = str(BENCH16.parent / data["dbc"])
    path = cache / f"bench{n_vars}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


FAULTS = ("bias", "spike", "dropout", "invalid", "freeze", "drift")


def scenario_for(config: Path, seconds: float) -> dict[str, Any]:
    """Every variable near the middle of its range, moving slowly, four noisy sensors, and
    one fault every 60 s on a lane and a fault kind that go round."""
    data = yaml.safe_load(config.read_text())
    variables = {}
    for v, var in enumerate(data["variables"]):
        r = var["params"]["range"]
        mid, span = (r["lower"] + r["upper"]) / 2, r["upper"] - r["lower"]
        noise = {"kind": "noise", "sigma": span * 1e-4}
        sensors: list[dict[str, Any]] = [
            {"offset": span * 0.001 * (i - 1.5), "faults": [dict(noise)]} for i in range(4)
        ]
        for j, start in enumerate(range(30, int(seconds) - 10, 60)):
            kind = FAULTS[(j + v) % len(FAULTS)]
            fault: dict[str, Any] = {"kind": kind, "start_s": start, "end_s": start + 5}
            if kind in ("bias", "spike"):
                fault["value"] = span * 0.1
                if kind == "spike":
                    fault["end_s"] = start + 0.05
            elif kind == "freeze":
                fault["value"] = mid
            elif kind == "drift":
                fault["rate"] = span * 0.02
            sensors[(j + v) % 4]["faults"].append(fault)
        variables[var["name"]] = {
            "truth": {"kind": "sine", "mean": mid, "amplitude": span * 0.1, "frequency_hz": 0.01},
            "sensors": sensors,
        }
    return {"duration_s": seconds, "seed": 1, "variables": variables}


def generate(config: Path, seconds: float, fmt: str, cache: Path, base: float) -> Path:
    """The log of ``seconds``: simulated for ``base`` seconds (the short log), and a longer
    one made of the short one repeated, each copy shifted by ``base`` (the simulator's
    DBC encoding costs ~30 us a frame: an hour of 16 variables would take 12 minutes)."""
    from gateway.daemon.builder import load
    from gateway.files.logs import iter_frames
    from gateway.files.logs.write import LogWriter
    from gateway.tools.simulate import Simulation, parse_scenario, write_simulation

    out = cache / f"{config.stem}-{seconds:g}s.{fmt}"
    if out.exists():
        return out
    if seconds > base:
        short = generate(config, base, fmt, cache, base)
        t = time.perf_counter()
        with LogWriter(out, fmt, start=1_700_000_000.0) as w:
            for k in range(round(seconds / base)):
                for msg in iter_frames(short):
                    w.write(msg, msg.timestamp + k * base)
        print(
            f"  made {out.name}: {w.frames} frames in {time.perf_counter() - t:.0f} s", flush=True
        )
        return out
    gw = load(config)
    spec = parse_scenario(scenario_for(config, seconds), f"<bench {config.stem}>", cache)
    t = time.perf_counter()
    n = write_simulation(Simulation(spec, gw.config, gw.db), out, fmt, truth=False)
    print(f"  generated {out.name}: {n} frames in {time.perf_counter() - t:.0f} s", flush=True)
    return out


REPLAY = (
    "import resource, sys, time\n"
    "from gateway.cli import main\n"
    "t = time.perf_counter()\n"
    "rc = main(sys.argv[1:])\n"
    "ru = resource.getrusage(resource.RUSAGE_SELF)\n"
    "print(time.perf_counter() - t, ru.ru_maxrss, ru.ru_utime + ru.ru_stime)\n"
    "sys.exit(rc)\n"
)


STAGES = (
    "import sys, time\n"
    "from gateway.daemon.builder import load\n"
    "from gateway.files.logs import read_logs\n"
    "from gateway.core.stepper import Stepper\n"
    "log, config = sys.argv[1], sys.argv[2]\n"
    "t = time.perf_counter()\n"
    "n = sum(1 for _ in read_logs([log]))\n"
    "read_s = time.perf_counter() - t\n"
    "gw = load(config)\n"
    "logs = read_logs([log])\n"
    "t = time.perf_counter()\n"
    "it = iter(logs)\n"
    "msg, t0 = next(it)\n"
    "stepper = Stepper(gw.pipeline, gw.settings, t0 - gw.settings.period_s / 2)\n"
    "stepper.feed(msg, t0)\n"
    "steps = sum(1 for _ in stepper.run(it))\n"
    "step_s = time.perf_counter() - t\n"
    "print(n, read_s, step_s)\n"
)


#: the per-frame budget, in CPU seconds of one child (the load changes wall time, not this):
#: python-can's reader, quadvote's, then on the first BUDGET_FRAMES frames held in memory
#: the pipeline's feed (decode and sample table), the stepping core around it (ready, the
#: steps: bank step, encode, events), and the output log's writer on the input frames
BUDGET_FRAMES = 400_000
BUDGET = (
    "import itertools, os, sys, tempfile, time\n"
    "import can\n"
    "from gateway.daemon.builder import load\n"
    "from gateway.files.logs import read_logs\n"
    "from gateway.files.logs.write import LogWriter\n"
    "from gateway.core.stepper import Stepper\n"
    "log, config, n = sys.argv[1], sys.argv[2], int(sys.argv[3])\n"
    "cpu = time.process_time\n"
    "t = cpu(); k = sum(1 for _ in itertools.islice(can.LogReader(log), n)); floor = cpu() - t\n"
    "t = cpu(); frames = list(itertools.islice(read_logs([log]), n)); read = cpu() - t\n"
    "gw = load(config)\n"
    "t = cpu()\n"
    "for msg, ts in frames: gw.pipeline.feed(msg, ts)\n"
    "feed = cpu() - t\n"
    "gw = load(config)\n"
    "stepper = Stepper(gw.pipeline, gw.settings, frames[0][1] - gw.settings.period_s / 2)\n"
    "t = cpu(); steps = sum(1 for _ in stepper.run(frames)); run = cpu() - t\n"
    "fmt = log.rsplit('.', 1)[1]\n"
    "with tempfile.TemporaryDirectory() as d:\n"
    "    with LogWriter(os.path.join(d, 'out.' + fmt), fmt) as w:\n"
    "        t = cpu()\n"
    "        for msg, ts in frames: w.write(msg, ts)\n"
    "        write = cpu() - t\n"
    "print(k, floor, read, feed, run, write, steps)\n"
)


def child(argv: list[str]) -> tuple[float, str]:
    """Run ``argv``; (wall seconds, stdout)."""
    t = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, check=False, cwd=ROOT)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{proc.stderr}")
    return wall, proc.stdout


@dataclass
class Result:
    fmt: str
    n_vars: int
    seconds: float
    frames: int
    floor_fps: float
    replay_fps: float
    rss_kib: int
    floor_cpu_s: float  # the floor child's CPU time (the read alone)
    cpu_s: float  # the replay child's CPU time (start-up included)

    @property
    def cpu_ratio(self) -> float:
        """replay / floor in CPU time: what the load changes least."""
        return self.floor_cpu_s / self.cpu_s

    @property
    def ratio(self) -> float:
        return self.replay_fps / self.floor_fps


def measure(log: Path, config: Path, work: Path, extra: tuple[str, ...] = ()) -> Result:
    """One floor and one replay of ``log`` (``extra``: replay options, e.g. --per-frame)."""
    _, out = child([sys.executable, "-c", FLOOR, str(log)])
    frames, read_s, floor_cpu_s = out.split()
    n = int(frames)
    outdir = work / log.stem
    shutil.rmtree(outdir, ignore_errors=True)
    _, out = child(
        [sys.executable, "-c", REPLAY, "replay", str(log), "-c", str(config), "-o", str(outdir),
         "--no-progress", *extra]
    )  # fmt: skip
    replay_s, rss, cpu_s = out.splitlines()[-1].split()
    shutil.rmtree(outdir, ignore_errors=True)
    want = "replay path: per-frame" if "--per-frame" in extra else "replay path: columnar"
    if want not in out:  # a figure of the other path would be mislabelled
        raise SystemExit(f"{log}: not replayed on the expected path ({want}):\n{out}")
    fmt = log.suffix[1:]
    n_vars = len(yaml.safe_load(config.read_text())["variables"])
    seconds = float(log.stem.rsplit("-", 1)[1].rstrip("s"))
    return Result(
        fmt, n_vars, seconds, n, n / float(read_s), n / float(replay_s), int(rss),
        float(floor_cpu_s), float(cpu_s),
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 min and 20 s logs (smoke run)")
    parser.add_argument("--long", type=float, default=3600.0, metavar="S", help="the long log (s)")
    parser.add_argument(
        "--short", type=float, default=600.0, metavar="S", help="the short log (s), simulated"
    )
    parser.add_argument("--formats", default="blf,asc")
    parser.add_argument("--vars", default="1,16")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/quadvote-bench-replay"))
    parser.add_argument(
        "--breakdown", action="store_true", help="also time the stages with 16 variables"
    )
    parser.add_argument(
        "--paths",
        type=int,
        default=0,
        metavar="N",
        help="instead: N alternated runs of the columnar and the per-frame replay with 16 "
        "variables on the short log of each format (medians, CPU time; issue 19's targets)",
    )
    parser.add_argument(
        "--against",
        type=Path,
        metavar="DIR",
        help="with --paths: the columnar replay of this tree against that of the source tree "
        "DIR (another checkout: its gateway package is imported there), alternated, CPU time "
        "of the replay call alone",
    )
    args = parser.parse_args(argv)
    long_s, short_s = (120.0, 20.0) if args.quick else (args.long, args.short)
    args.cache.mkdir(parents=True, exist_ok=True)
    print(f"load average {os.getloadavg()[0]:.2f}; logs in {args.cache}", flush=True)
    if args.paths and args.against:
        return compare_trees(args, short_s)
    if args.paths:
        return compare_paths(args, short_s)
    results = []
    for n_vars in (int(x) for x in args.vars.split(",")):
        config = config_for(n_vars, args.cache)
        for fmt in args.formats.split(","):
            for seconds in (long_s, short_s):
                log = generate(config, seconds, fmt, args.cache, short_s)
                r = measure(log, config, args.cache)
                results.append(r)
                print(
                    f"  {fmt} {n_vars:2d} vars {seconds / 60:5.1f} min: {r.frames} frames, floor "
                    f"{r.floor_fps / 1e3:6.1f} k/s, replay {r.replay_fps / 1e3:6.1f} k/s "
                    f"({r.ratio:.2f} of the floor), peak RSS {r.rss_kib / 1024:.0f} MiB; CPU us a "
                    f"frame: floor {r.floor_cpu_s * 1e6 / r.frames:.2f}, replay "
                    f"{r.cpu_s * 1e6 / r.frames:.2f} ({r.cpu_ratio:.2f})",
                    flush=True,
                )
    if args.breakdown:
        config = config_for(16, args.cache)
        for fmt in args.formats.split(","):
            log = generate(config, long_s, fmt, args.cache, short_s)
            _, out = child([sys.executable, "-c", STAGES, str(log), str(config)])
            n, read_s, step_s = out.split()
            floor = next(r for r in results if (r.fmt, r.n_vars, r.seconds) == (fmt, 16, long_s))
            print(
                f"  {fmt} 16 vars, where the time goes (frames/s): python-can's reader "
                f"{floor.floor_fps / 1e3:.1f} k; quadvote's reader (reports, merge) "
                f"{int(n) / float(read_s) / 1e3:.1f} k; reader + decode + stepping core + "
                f"bank step + encode, no outputs {int(n) / float(step_s) / 1e3:.1f} k; "
                f"the whole replay {floor.replay_fps / 1e3:.1f} k",
                flush=True,
            )
            _, out = child(
                [sys.executable, "-c", BUDGET, str(log), str(config), str(BUDGET_FRAMES)]
            )
            k, *cpu, steps = out.split()
            lib, read, feed, run, write = (float(x) * 1e6 / int(k) for x in cpu)
            print(
                f"  {fmt} 16 vars, CPU us per frame over {int(k)} frames "
                f"({int(k) / int(steps):.1f} frames a step): python-can's reader {lib:.2f}; "
                f"quadvote's reader {read:.2f}; "
                f"feed (decode, sample table) {feed:.2f}; stepping core with the steps (ready, "
                f"bank step, encode, events) {run - feed:.2f} more; output log writer on the "
                f"input frames {write:.2f}",
                flush=True,
            )
    print(f"\nsummary (one run each; load average now {os.getloadavg()[0]:.2f})")
    print(f"{'format':6} {'vars':>4} {'floor k/s':>10} {'replay k/s':>10} {'ratio':>6} "
          f"{'CPU ratio':>9} {'RSS long':>9} {'RSS short':>9} {'RSS ratio':>9}")  # fmt: skip
    for r in results:
        if r.seconds != long_s:
            continue
        short = next(
            s for s in results if (s.fmt, s.n_vars, s.seconds) == (r.fmt, r.n_vars, short_s)
        )
        print(
            f"{r.fmt:6} {r.n_vars:4d} {r.floor_fps / 1e3:10.1f} {r.replay_fps / 1e3:10.1f} "
            f"{r.ratio:6.2f} {r.cpu_ratio:9.2f} {r.rss_kib / 1024:8.0f}M "
            f"{short.rss_kib / 1024:8.0f}M {r.rss_kib / short.rss_kib:9.3f}"
        )
    return 0


def compare_paths(args: Any, seconds: float) -> int:
    """Columnar against per-frame replay and the floor, alternated, medians of CPU time."""
    import statistics

    config = config_for(16, args.cache)
    rows = []
    for fmt in args.formats.split(","):
        log = generate(config, seconds, fmt, args.cache, 60.0 if seconds > 60 else seconds)
        got: dict[str, list[Result]] = {"columnar": [], "per-frame": []}
        for _ in range(args.paths):
            got["columnar"].append(measure(log, config, args.cache))
            got["per-frame"].append(measure(log, config, args.cache, ("--per-frame",)))
        for path, rs in got.items():
            floor = statistics.median(r.floor_cpu_s for r in rs)
            cpu = statistics.median(r.cpu_s for r in rs)
            rss = statistics.median(r.rss_kib for r in rs)
            rows.append((fmt, path, rs[0].frames, floor, cpu, rss))
            print(
                f"  {fmt} {path:9}: {rs[0].frames} frames, CPU us a frame: floor "
                f"{floor * 1e6 / rs[0].frames:.2f}, replay {cpu * 1e6 / rs[0].frames:.2f} "
                f"(CPU ratio {floor / cpu:.2f}), peak RSS {rss / 1024:.0f} MiB",
                flush=True,
            )
    print(f"load average now {os.getloadavg()[0]:.2f}")
    return 0


#: one replay in a child, CPU time of the ``replay()`` call alone (no start-up, no imports):
#: frames, CPU seconds, the path taken
REPLAY_CALL = (
    "import sys, tempfile, time\n"
    "from gateway.daemon.builder import load\n"
    "from gateway.files.logs import read_logs\n"
    "from gateway.tools.replay import replay\n"
    "log, config = sys.argv[1], sys.argv[2]\n"
    "gw = load(config)\n"
    "logs = read_logs([log])\n"
    "with tempfile.TemporaryDirectory() as d:\n"
    "    t = time.process_time()\n"
    "    s = replay(gw, logs, d, log_names=[log], progress=False)\n"
    "    cpu = time.process_time() - t\n"
    "print(s.frames_in, cpu, s.path.replace(' ', '_'))\n"
)


def compare_trees(args: Any, seconds: float) -> int:
    """This tree's replay against the tree ``--against``'s, alternated in child processes
    (each imports the gateway package of its own tree), medians of the CPU time of the
    replay call."""
    import statistics

    config = config_for(16, args.cache)
    trees = {"this": ROOT, "against": args.against.resolve()}
    for fmt in args.formats.split(","):
        log = generate(config, seconds, fmt, args.cache, 60.0 if seconds > 60 else seconds)
        cpu: dict[str, list[float]] = {k: [] for k in trees}
        frames, paths = 0, {}
        for _ in range(args.paths):
            for name, tree in trees.items():
                proc = subprocess.run(
                    [sys.executable, "-c", REPLAY_CALL, str(log), str(config)],
                    capture_output=True, text=True, check=False, cwd=tree,
                )  # fmt: skip
                if proc.returncode != 0:
                    raise SystemExit(f"replay in {tree} failed:\n{proc.stderr}")
                n, c, path = proc.stdout.split()
                frames, paths[name] = int(n), path
                cpu[name].append(float(c))
        med = {k: statistics.median(v) for k, v in cpu.items()}
        print(
            f"  {fmt}: {frames} frames, CPU us a frame (median of {args.paths}, alternated): "
            f"this tree {med['this'] * 1e6 / frames:.2f} ({paths['this']}), {args.against} "
            f"{med['against'] * 1e6 / frames:.2f} ({paths['against']}); "
            f"{med['against'] / med['this']:.2f}x; load average "
            f"{os.getloadavg()[0]:.2f}",
            flush=True,
        )
        for k, v in cpu.items():
            print(f"    {k}: " + " ".join(f"{x * 1e6 / frames:.2f}" for x in v), flush=True)
    print(f"load average now {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
