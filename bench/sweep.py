"""Sweep benchmark: lane-cycles per second on one core, and the scaling on a LocalCluster.

The work: a generated one-hour, 100 Hz log of AOA with a fault every 40 s (bias, drift,
spike, freeze, stuck, saturation, an in-band oscillation, dropout, flickering validity,
background noise on every sensor), written by the simulator with its ground truth, and
swept by quadvote's own ``sweep`` (the decode and stepping core, the bank, the scoring,
the output files: everything a user waits for).

* **one core**: the sweep in its own process with 1,000 and 4,096 parameter sets,
  end to end, as lane-cycles per second (sets x cycles / seconds), with where the time
  went: the log through the decode and stepping core, the bank alone on the same
  inputs, the measurements, the files. Target: at least 5 million.
* **scaling**: 8 ten-minute logs on a LocalCluster of 1 and of 2 worker processes
  (the cluster started beforehand, its start-up given apart). Target: a speedup of at
  least 1.7 on 2 cores.
* **overhead**: one ten-minute log, single process beside the LocalCluster.

The load average is printed with each phase: on a shared machine the figures mean
something only next to it.

    python bench/sweep.py                      # everything (about 15 minutes, quiet machine)
    python bench/sweep.py --duration 600 --no-scaling   # a quicker look at one core
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gateway.daemon.builder import load  # noqa: E402
from gateway.tools.simulate import Simulation, parse_scenario, write_simulation  # noqa: E402
from gateway.tools.sweep import engine  # noqa: E402
from gateway.tools.sweep.grid import parse_grid  # noqa: E402
from gateway.tools.sweep.run import sweep  # noqa: E402
from gateway.tools.sweep.score import step_lanes  # noqa: E402
from gateway.voter import VoterBank  # noqa: E402

CONFIG = ROOT / "config" / "bench.yaml"
TARGET_RATE = 5e6
TARGET_SPEEDUP = 1.7
#: fault kind -> (duration s, arguments); one every 40 s, on sensors 1..4 in turn
FAULTS = [
    ("bias", 10, {"value": 2.5}),
    ("drift", 8, {"rate": 0.5}),
    ("spike", 0.05, {"value": 4.0}),
    ("freeze", 8, {"value": 0.0}),
    ("stuck", 8, {}),
    ("saturation", 5, {"limit": 10.0}),
    ("oscillation", 5, {"amplitude": 1.5, "rad_s": 15.0}),
    ("dropout", 2, {}),
    ("invalid", 4, {"probability": 0.4}),
]


def scenario(duration: float, seed: int) -> dict:
    sensors: list[dict] = [{"faults": [{"kind": "noise", "sigma": 0.02}]} for _ in range(4)]
    t, j = 20.0, 0
    while t + 15 < duration:
        kind, length, args = FAULTS[j % len(FAULTS)]
        sensors[j % 4]["faults"].append({"kind": kind, "start_s": t, "end_s": t + length, **args})
        t += 40.0
        j += 1
    return {
        "description": f"{duration:g} s of AOA with a fault every 40 s",
        "duration_s": duration,
        "seed": seed,
        "variables": {
            "AOA": {
                "truth": {"kind": "sine", "mean": 3.0, "amplitude": 2.0, "frequency_hz": 0.02},
                "sensors": sensors,
            }
        },
    }


def generate(path: Path, duration: float, seed: int) -> Path:
    if path.exists() and path.with_suffix("").with_name(path.stem + ".faults.json").exists():
        return path
    gw = load(CONFIG)
    spec = parse_scenario(scenario(duration, seed), f"<bench {path.name}>", ROOT)
    t0 = time.perf_counter()
    frames = write_simulation(Simulation(spec, gw.config, gw.db), path, "blf")
    print(f"  generated {path.name}: {frames} frames in {time.perf_counter() - t0:.1f} s")
    return path


def grid_of(sets: int) -> dict:
    """``sets`` distinct sets: a product over four keys, cut to size with listed sets."""
    values = {
        "miscompare.persistent_on": [1.2, 1.5, 1.8, 2.2, 2.6, 3.0, 3.5, 4.0],
        "miscompare.filter_tau_s": [0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0],
        "consolidation.healing_s": [2.0, 5.0, 10.0, 20.0],
        "oscillation.amplitude_threshold": [0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0],
        "split.persistence_s": [0.2, 0.5, 1.0, 2.0],
    }
    import itertools

    out = []
    for combo in itertools.islice(itertools.product(*values.values()), sets):
        out.append(dict(zip(values, combo, strict=True)))
    return {"variable": "AOA", "sets": out}


def load_avg() -> str:
    a, b, c = os.getloadavg()
    return f"load {a:.2f} {b:.2f} {c:.2f}"


class Host:
    """What the machine did meanwhile: its CPUs' busy and steal shares (/proc/stat)."""

    def __init__(self) -> None:
        self.start = self._read()

    @staticmethod
    def _read() -> list[int]:
        with open("/proc/stat") as f:
            return [int(x) for x in f.readline().split()[1:]]

    def share(self) -> str:
        now = self._read()
        d = [b - a for a, b in zip(self.start, now, strict=False)]
        total = sum(d) or 1
        idle = d[3] + d[4]
        steal = d[7] if len(d) > 7 else 0
        busy = (total - idle) / total
        return f"host CPUs {busy:.0%} busy, {steal / total:.1%} stolen, {load_avg()}"


def one_core(log: Path, sets_list: list[int], out: Path) -> None:
    gw = load(CONFIG)
    base = gw.config.variable("AOA").params
    print(f"\n## One core: {log.name} ({load_avg()})")
    engine._inputs.clear()
    spec0 = engine.SweepSpec(str(CONFIG.resolve()), "AOA", parse_grid(grid_of(1), "<g>"), True)
    t0, c0 = time.perf_counter(), time.process_time()
    inputs, truth, _ = engine.log_inputs(spec0, str(log))
    capture_wall, capture_s = time.perf_counter() - t0, time.process_time() - c0
    n = inputs.steps
    frames = inputs.log["frames"]
    print(
        f"decode + stepping core: {n} cycles, {frames} frames in {capture_wall:.1f} s, CPU "
        f"{capture_s:.1f} s ({capture_s / n * 1e6:.1f} us per cycle, "
        f"{capture_s / frames * 1e6:.2f} us per frame)"
    )
    print("| sets | end to end | lane-cycles/s | capture (CPU) | bank alone (CPU) | "
          "measurements (CPU) | files + rest (CPU) | target |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for sets in sets_list:
        grid = parse_grid(grid_of(sets), "<bench grid>")
        params = [grid.params(base, i) for i in range(sets)] + [base]
        # the bank alone on these inputs, a slice of the log (every lane the same inputs)
        k = min(n, 20_000)
        bank = VoterBank(params)
        xs = np.broadcast_to(inputs.values[:k, None, :], (k, len(params), 4))
        vs = np.broadcast_to(inputs.valid[:k, None, :], (k, len(params), 4))
        rs = np.broadcast_to(inputs.reset[:k, None], (k, len(params)))
        t0 = time.process_time()  # CPU time: on a shared machine the wall clock waits
        for j in range(k):
            bank.step(xs[j], vs[j], rs[j])
        bank_step = (time.process_time() - t0) / k
        # the lanes and their measurements, on the same slice
        head = dataclasses.replace(
            inputs,
            slot=inputs.slot[:k],
            values=inputs.values[:k],
            valid=inputs.valid[:k],
            reset=inputs.reset[:k],
        )
        t0 = time.process_time()
        step_lanes(head, params, truth)
        lanes_step = (time.process_time() - t0) / k
        # end to end, cold: the log decoded again, the files written
        engine._inputs.clear()
        host = Host()
        t0, c0 = time.perf_counter(), time.process_time()
        result = sweep(CONFIG, [log], grid, out / f"one-{sets}", progress=False)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        lanes = result.spec.n_sets  # the config's own set is one more when not in the grid
        rate = lanes * n / total
        rest = cpu - capture_s - lanes_step * n
        verdict = "met" if rate >= TARGET_RATE else "missed"
        print(f"| {sets} | {total:.1f} s | {rate / 1e6:.2f} M | "
              f"{capture_s / n * 1e6:.0f} us | {bank_step * 1e6:.0f} us "
              f"({sets / bank_step / 1e6:.1f} M/s) | {(lanes_step - bank_step) * 1e6:.0f} us | "
              f"{rest / n * 1e6:.0f} us | >= 5 M: {verdict} |")  # fmt: skip
        print(f"|  | CPU {cpu:.1f} s: {lanes * n / cpu / 1e6:.2f} M per CPU-second; the process "
              f"had {cpu / total:.0%} of a core; {host.share()} | | | | | |")  # fmt: skip
        assert result.lane_cycles == lanes * n
    print(f"(per cycle; {load_avg()} at the end)")


def timed_cluster(workers: int):
    import distributed

    t0 = time.perf_counter()
    cluster = distributed.LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, silence_logs=50,
    )  # fmt: skip
    client = distributed.Client(cluster.scheduler_address)
    client.wait_for_workers(workers)
    return cluster, client, time.perf_counter() - t0


def scaling(logs: list[Path], sets: int, out: Path) -> None:
    grid = parse_grid(grid_of(sets), "<bench grid>")
    print(f"\n## Scaling: {len(logs)} logs x {sets} sets ({load_avg()})")
    times = {}
    for workers in (1, 2):
        cluster, client, startup = timed_cluster(workers)
        try:
            host = Host()
            t0 = time.perf_counter()
            r = sweep(CONFIG, logs, grid, out / f"scale-{workers}",
                      scheduler=cluster.scheduler_address, progress=False)  # fmt: skip
            times[workers] = time.perf_counter() - t0
        finally:
            client.close()
            cluster.close()
        print(f"LocalCluster of {workers}: {times[workers]:.1f} s "
              f"({r.lane_cycles / times[workers] / 1e6:.2f} M lane-cycles/s; the units' CPU "
              f"{r.unit_cpu_seconds:.1f} s in {r.unit_seconds:.1f} s of unit time; "
              f"cluster start-up {startup:.1f} s, apart; {host.share()})")  # fmt: skip
    speedup = times[1] / times[2]
    verdict = "met" if speedup >= TARGET_SPEEDUP else "missed"
    print(f"speedup 1 -> 2 workers: {speedup:.2f} (target >= {TARGET_SPEEDUP}: {verdict})")


def overhead(log: Path, sets: int, out: Path) -> None:
    grid = parse_grid(grid_of(sets), "<bench grid>")
    print(f"\n## Overhead: one log, {sets} sets ({load_avg()})")
    runs = []
    for _ in range(3):
        engine._inputs.clear()
        t0 = time.perf_counter()
        sweep(CONFIG, [log], grid, out / "over-local", progress=False)
        runs.append(time.perf_counter() - t0)
    local = statistics.median(runs)
    print(f"single process: {local:.2f} s (median of 3)")
    for workers in (1, 2):
        cluster, client, startup = timed_cluster(workers)
        try:
            runs = []
            for _ in range(3):
                client.run(engine._inputs.clear)  # every run decodes the log again
                t0 = time.perf_counter()
                r = sweep(CONFIG, [log], grid, out / f"over-{workers}",
                          scheduler=cluster.scheduler_address, progress=False)  # fmt: skip
                runs.append(time.perf_counter() - t0)
        finally:
            client.close()
            cluster.close()
        t = statistics.median(runs)
        units = r.summary["run"]["units"]
        print(
            f"LocalCluster of {workers}: {t:.2f} s (median of 3; {units} units), "
            f"{t / local:.2f}x the single process; start-up {startup:.1f} s apart"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="the one-core log (s)")
    ap.add_argument("--sets", default="1000,4096", help="set counts of the one-core runs")
    ap.add_argument("--logs", type=int, default=8, help="logs of the scaling runs")
    ap.add_argument("--log-duration", type=float, default=600.0, help="each scaling log (s)")
    ap.add_argument("--scaling-sets", type=int, default=1000)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/quadvote-bench-sweep"))
    ap.add_argument("--no-one-core", action="store_true")
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--no-overhead", action="store_true")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    out = args.cache / "out"
    print(f"# quadvote sweep benchmark ({os.cpu_count()} CPUs, {load_avg()})")
    if not args.no_one_core:
        log = generate(args.cache / f"hour-{args.duration:g}.blf", args.duration, 0)
        one_core(log, [int(s) for s in args.sets.split(",")], out)
    if not (args.no_scaling and args.no_overhead):
        logs = [generate(args.cache / f"flight-{i}-{args.log_duration:g}.blf",
                         args.log_duration, i) for i in range(args.logs)]  # fmt: skip
        if not args.no_scaling:
            scaling(logs, args.scaling_sets, out)
        if not args.no_overhead:
            overhead(logs[0], args.scaling_sets, out)
    print(f"\n({load_avg()} at the end)")


if __name__ == "__main__":
    main()
