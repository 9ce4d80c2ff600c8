"""Demo benchmark: what ``quadvote demo`` costs per cycle, by part, and whether it kept time.

Each run plays the live demo as ``quadvote demo`` does (the calibration, the
loop, the player, the listener, the live view drawn as in a terminal, into
/dev/null) and prints, beside the load average before and after:

* the CPU per cycle of each part, from thread time (the CPU a thread used, not
  the wall time it took, so a loaded machine does not inflate it): the loop
  (the gateway: wait, receive, step, sends), the recording of each step for the
  view and the summary (the loop's ``after_slot`` hook), the view (the main
  thread: drawing), the player (the sensors), the listener, and the whole
  process over the run;
* the cycles the run did not keep (skipped, or voted on late or stale frames:
  the demo's own bound), the loop's overruns and late wake-ups, and the cause
  the summary names when a run misses real time;
* the margin: for each slot, the least time from the send of one of its sensor
  frames to its deadline (half a period when the player is on time), its
  distribution, the player's and the loop's worst wake-up, and of the stale
  cycles how many the player sent late and how many the loop took late.

    python bench/demo.py                    # 5 runs at the default speed
    python bench/demo.py --speed 1 --runs 1
    python bench/demo.py --speed 2 --runs 0 --wakeups 4000   # the machine's wake-up tail
"""

from __future__ import annotations

import argparse
import contextlib
import os
import queue
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gateway.cli.demo import SPEED_DEFAULT, Setup, _Live
from gateway.daemon import rt
from gateway.daemon.loop import Loop
from gateway.tools.demo.view import Terminal

PARTS = ("loop", "record", "view", "player", "listener", "process")


def load_avg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def one(speed: float, live_view: bool) -> dict[str, Any]:
    setup = Setup.made()
    args = argparse.Namespace(speed=speed, no_live=not live_view, virtual=False, mode=None)
    with open(os.devnull, "w") as null:
        live = _Live(setup.gw, setup.sim, setup.frames, args, Terminal(null, tty=True))
        before = load_avg()
        live.run()
        after = load_avg()
    rt = live.realtime
    n = max(1, live.loop.stats.steps)
    out: dict[str, Any] = {f"{k}_ms": live.cpu.get(k, 0.0) / n * 1e3 for k in PARTS}
    # the margin of each slot: its frames' least time from send to deadline, real ms
    margin = live.send_margin[np.isfinite(live.send_margin)] / speed * 1e3
    lateness = np.array(live.loop.stats.lateness_s) / speed * 1e3
    out.update(
        margin=(
            f"margin min {margin.min():.2f} p0.1 {np.percentile(margin, 0.1):.2f} "
            f"p1 {np.percentile(margin, 1):.2f} p50 {np.median(margin):.2f} of "
            f"{rt.half_period_s * 1e3:.2f} ms; player late max {rt.max_send_late_s * 1e3:.2f}; "
            f"loop late p99 {np.percentile(lateness, 99):.2f} max {lateness.max():.2f} ms"
        ),
        sent_late=len(rt.sent_late),
        off=rt.off,
        skipped=len(rt.skipped),
        stale=len(rt.stale),
        overruns=rt.overruns,
        late=rt.late,
        cause=live.blame.line() if live.blame is not None else "",
        held=live.calibration.max_speed,
        load=f"{before} -> {after}",
    )
    return out


def wakeups(speed: float, cycles: int, beside: bool) -> str:
    """How late one Python thread wakes up on the demo's grid, with nothing of the demo.

    The thread sleeps to the middle of each slot as the player does (``period / speed``
    real seconds apart); ``beside``: with a second thread that does what the loop does
    in a cycle's CPU (0.4 ms of Python at the slot's end, woken by each of the four frames
    the first puts on a queue). The machine's own wake-up tail, apart from the demo's.
    """
    period = 0.01 / speed
    frames: queue.Queue[int] = queue.Queue()
    late: list[float] = []
    t0 = time.monotonic() + 0.05

    def sleeper() -> None:
        for k in range(cycles):
            due = t0 + (k + 0.5) * period
            now = time.monotonic()
            while now < due:
                time.sleep(due - now)
                now = time.monotonic()
            late.append(now - due)
            if beside:
                for i in range(4):
                    frames.put(i)

    def loop() -> None:
        x = np.zeros(100)
        for k in range(cycles):
            deadline = t0 + (k + 1) * period
            while (left := deadline - time.monotonic()) > 0:
                with contextlib.suppress(queue.Empty):
                    frames.get(timeout=left)
            end = time.thread_time() + 0.0004
            while time.thread_time() < end:
                x += 1

    threads = [threading.Thread(target=sleeper)] + (
        [threading.Thread(target=loop)] if beside else []
    )
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ms = np.array(late) * 1e3
    half = period / 2 * 1e3
    return (
        f"a lone thread's wake-ups at {speed:g}x{' beside a loop-like thread' if beside else ''}: "
        f"p50 {np.median(ms):.3f} p99 {np.percentile(ms, 99):.2f} p99.9 "
        f"{np.percentile(ms, 99.9):.2f} max {ms.max():.2f} ms; later than half a period "
        f"({half:.2f} ms): {(ms > half).sum()} of {cycles}; load {load_avg()}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speed", type=float, default=SPEED_DEFAULT)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-live", action="store_true", help="without the live view")
    ap.add_argument(
        "--wakeups",
        type=int,
        default=0,
        metavar="N",
        help="first, N cycles of a lone sleeping thread on the demo's grid, alone and beside "
        "a loop-like thread (the machine's own wake-up tail)",
    )
    ap.add_argument(
        "--slice",
        choices=("sensors", "both", "none"),
        default="sensors",
        help="which threads ask for the short scheduler slice (gateway.daemon.rt.set_slice): "
        "the sensors' as the demo does, also the loop's, or none; to compare",
    )
    a = ap.parse_args(argv)
    if a.slice == "none":
        rt.set_slice = lambda ns=100_000: False
    elif a.slice == "both":
        run = Loop.run

        def sliced(self: Loop, duration: float | None = None) -> Any:
            rt.set_slice()
            return run(self, duration)

        Loop.run = sliced  # type: ignore[method-assign]
    if a.wakeups:
        print(wakeups(a.speed, a.wakeups, beside=False))
        print(wakeups(a.speed, a.wakeups, beside=True))
    print(
        f"quadvote demo at {a.speed:g}x, {a.runs} runs, live view {not a.no_live}, "
        f"short slice: {a.slice}"
    )
    head = " ".join(f"{p:>8}" for p in PARTS)
    print(f"{'run':>3} {head}   (CPU ms per cycle)   off skip stale over  late  held  load")
    rows = []
    for k in range(a.runs):
        r = one(a.speed, not a.no_live)
        rows.append(r)
        cpu = " ".join(f"{r[f'{p}_ms']:8.3f}" for p in PARTS)
        print(
            f"{k + 1:>3} {cpu}   {'':19} {r['off']:4} {r['skipped']:4} {r['stale']:5} "
            f"{r['overruns']:4} {r['late']:5} {r['held']:5.1f}x  {r['load']}"
        )
        print(
            f"    {r['margin']}; not kept: {r['skipped']} skipped, {r['sent_late']} sent late "
            f"by the player, {r['stale'] - r['sent_late']} taken late by the loop"
        )
        if r["cause"]:
            print(f"    {r['cause']}")
    if not rows:
        return 0
    med = " ".join(f"{statistics.median(float(r[f'{p}_ms']) for r in rows):8.3f}" for p in PARTS)
    print(f"med {med}")
    print(f"runs that kept real time: {sum(1 for r in rows if r['off'] == 0)} of {len(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
