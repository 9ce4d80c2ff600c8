"""Fleet replay benchmark: 8 logs in one process against a 2-worker LocalCluster.

The work: ``--logs`` generated 100 Hz logs (``config/bench.yaml``; AOA with a fault every
40 s, the sweep benchmark's scenario, each log its own seed) replayed by quadvote's own
fleet (:func:`gateway.tools.replay_fleet.fleet`: every log into its directory with every
output, and ``fleet.csv``): once in this process, once on a LocalCluster of
``--workers`` processes started beforehand (its start-up given apart), alternated
``--runs`` times. Printed: the medians, the speedup, the CPU time each process got
(the replays' own ``process_time``) and what the host's CPUs did meanwhile; the
outputs of the two are checked equal byte for byte after each pair.

    python bench/fleet.py                     # 8 two-minute logs, 2 workers, 3 pairs
    python bench/fleet.py --log-duration 30 --runs 1      # a smoke run
"""

from __future__ import annotations

import argparse
import filecmp
import shutil
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.sweep import CONFIG, Host, generate, load_avg, timed_cluster  # noqa: E402
from gateway.tools.replay_fleet import FleetResult, fleet  # noqa: E402


def same_files(a: Path, b: Path) -> bool:
    """Every file under ``a`` equals its namesake under ``b`` (the summaries name their
    own directory: both runs write to the same one in turn, compared after a move)."""
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    if files != sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file()):
        return False
    return all(filecmp.cmp(a / f, b / f, shallow=False) for f in files)


def cpu_line(r: FleetResult) -> str:
    per = sorted(r.cpu_per_process.values(), reverse=True)
    return " + ".join(f"{c:.1f}" for c in per) + f" s CPU in {len(per)} process(es)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=8)
    ap.add_argument("--log-duration", type=float, default=120.0, help="each log (s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=int, default=3, help="alternated pairs of runs")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/quadvote-bench-fleet"))
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    logs = [
        generate(args.cache / f"fleet-{args.log_duration:g}s-{i}.blf", args.log_duration, 100 + i)
        for i in range(args.logs)
    ]
    out = args.cache / "out"
    print(f"## Fleet: {len(logs)} logs of {args.log_duration:g} s, one process against a "
          f"LocalCluster of {args.workers} ({load_avg()})")  # fmt: skip
    cluster, client, startup = timed_cluster(args.workers)
    times: dict[str, list[float]] = {"one": [], "dask": []}
    try:
        for run in range(args.runs):
            for how in ("one", "dask"):
                shutil.rmtree(out, ignore_errors=True)
                host = Host()
                t0 = time.perf_counter()
                where = cluster.scheduler_address if how == "dask" else None
                r = fleet(CONFIG, logs, out, progress=False, scheduler=where)
                t = time.perf_counter() - t0
                times[how].append(t)
                frames = sum(int(o.summary["frames_in"]) for o in r.outcomes if o.summary)
                assert not r.failed, r.failed
                print(f"run {run + 1} {'one process' if how == 'one' else 'LocalCluster'}: "
                      f"{t:.1f} s, {frames / t / 1e3:.0f} k frames/s; {cpu_line(r)}; "
                      f"{host.share()}")  # fmt: skip
                shutil.rmtree(args.cache / f"out.{how}", ignore_errors=True)
                out.rename(args.cache / f"out.{how}")
            same = same_files(args.cache / "out.one", args.cache / "out.dask")
            print(f"  outputs of the pair equal byte for byte: {same}")
            if not same:
                raise SystemExit("the cluster's outputs differ from the single process's")
    finally:
        client.close()
        cluster.close()
    one, dask = statistics.median(times["one"]), statistics.median(times["dask"])
    print(f"median: one process {one:.1f} s, LocalCluster of {args.workers} {dask:.1f} s: "
          f"speedup {one / dask:.2f} (cluster start-up {startup:.1f} s, apart; "
          f"{load_avg()})")  # fmt: skip


if __name__ == "__main__":
    main()
