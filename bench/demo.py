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
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gateway.cli.demo import SPEED_DEFAULT, Setup, _Live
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speed", type=float, default=SPEED_DEFAULT)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-live", action="store_true", help="without the live view")
    a = ap.parse_args(argv)
    print(f"quadvote demo at {a.speed:g}x, {a.runs} runs, live view {not a.no_live}")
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
    med = " ".join(f"{statistics.median(float(r[f'{p}_ms']) for r in rows):8.3f}" for p in PARTS)
    print(f"med {med}")
    print(f"runs that kept real time: {sum(1 for r in rows if r['off'] == 0)} of {len(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
