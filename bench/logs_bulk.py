"""Log readers alone: python-can's ``can.LogReader`` against quadvote's bulk readers.

The log: ``bench/replay.py``'s 16-variable simulated recording (one minute by default,
100 Hz, about 382 500 frames), made once and cached. For each format, in one process,
runs alternated (python-can, bulk, python-can, bulk ...), CPU time of each:

* ``can.LogReader``: iterating python-can's reader, one ``can.Message`` a frame (what
  the issue's targets call the floor);
* ``bulk raw``: :meth:`BulkSource.raw_chunks`, the frames as arrays as the file holds
  them (the reader alone);
* ``bulk source``: :meth:`BulkSource.chunks`, with the source's policies (monotonic
  time, channels, range, the report), what the columnar replay iterates.

It prints the medians in frames per second and µs a frame, the ratios, and the load
average before and after: on a shared machine the figures mean something only next to it.

    python bench/logs_bulk.py                    # ASC, BLF, candump, 1 min, 5 runs each
    python bench/logs_bulk.py --formats asc --runs 7
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if sys.path and Path(sys.path[0]).resolve() == ROOT / "bench":
    sys.path[0] = str(ROOT)  # bench/gateway.py must not shadow the gateway package
sys.path.insert(0, str(ROOT / "bench"))

import can  # noqa: E402
from replay import config_for, generate  # noqa: E402

from gateway.files.logs.bulk import BulkSource  # noqa: E402


def python_can(path: Path) -> int:
    return sum(1 for _ in can.LogReader(str(path)))


def bulk_raw(path: Path) -> int:
    src = BulkSource(path)
    n = sum(len(c) for c in src.raw_chunks())
    if src.reader != "bulk":
        raise SystemExit(f"{path}: read by {src.reader}, not the bulk reader")
    return n


def bulk_source(path: Path) -> int:
    return sum(len(c) for c in BulkSource(path).chunks())


READERS: dict[str, Callable[[Path], int]] = {
    "can.LogReader": python_can,
    "bulk raw": bulk_raw,
    "bulk source": bulk_source,
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--formats", default="asc,blf,log", help="comma-separated: asc, blf, log")
    ap.add_argument("--seconds", type=float, default=60.0, help="the log's length (s)")
    ap.add_argument("--runs", type=int, default=5, help="alternated runs of each reader")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/quadvote-bench-replay"))
    args = ap.parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)
    config = config_for(16, args.cache)
    print(f"load average {os.getloadavg()[0]:.2f} (1 min), {args.runs} runs alternated")
    print(
        f"{'log':<28} {'reader':<14} {'frames':>8} {'k frames/s':>11} {'µs/frame':>9} {'ratio':>6}"
    )
    for fmt in args.formats.split(","):
        log = generate(config, args.seconds, fmt, args.cache, args.seconds)
        cpu: dict[str, list[float]] = {name: [] for name in READERS}
        counts: dict[str, int] = {}
        for _ in range(args.runs):
            for name, read in READERS.items():
                t = time.process_time()
                counts[name] = read(log)
                cpu[name].append(time.process_time() - t)
        if len(set(counts.values())) != 1:
            raise SystemExit(f"{log}: the readers disagree on the frame count: {counts}")
        floor = statistics.median(cpu["can.LogReader"])
        for name, times in cpu.items():
            med = statistics.median(times)
            n = counts[name]
            print(
                f"{log.name:<28} {name:<14} {n:>8} {n / med / 1e3:>11.1f} "
                f"{med / n * 1e6:>9.2f} {floor / med:>5.2f}x"
            )
    print(f"load average {os.getloadavg()[0]:.2f} (1 min) after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
