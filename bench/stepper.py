"""What the stepping core costs per cycle, beside the pipeline driven by hand.

    python bench/stepper.py                 # 1 and 16 variables, 5000 cycles each
    sudo chrt -f 50 python bench/stepper.py # as docs/benchmarks.md (less noise)

Frame mode, every sensor's frame once per cycle. Two ways through the same
pipeline, alternated in blocks of 500 cycles so that a noisy machine hits both alike:

* **stepper**: each frame through :meth:`Stepper.feed` (``Pipeline.ready`` after
  every frame, the step on the frame that completes the cycle), then
  ``close`` and ``advance``: what the live loop and replay do;
* **by hand**: every frame through :meth:`Pipeline.feed`, one ``ready()`` after
  the last, then ``step``: the policy the loop had before the stepping core (one
  check per batch taken off the bus).

It prints the median per cycle of each, their ratio, and the stepper's own
share (the difference) per frame.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BLOCK = 500


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=5000, help="cycles per way (default 5000)")
    p.add_argument("--variables", default="1,16", help="1, 16 or 1,16")
    args = p.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    print(f"{'vars':>4}  {'by hand':>9}  {'stepper':>9}  {'ratio':>6}  {'per frame':>9}")
    for nvars in (int(x) for x in args.variables.split(",")):
        hand, core, frames = measure(nvars, args.cycles)
        extra = (core - hand) / frames
        print(
            f"{nvars:>4}  {hand * 1e6:7.1f}us  {core * 1e6:7.1f}us  {core / hand:6.3f}  "
            f"{extra * 1e6:7.2f}us"
        )
    return 0


def measure(nvars: int, cycles: int) -> tuple[float, float, int]:
    """Median seconds per cycle (by hand, stepper) and the frames per cycle."""
    from gateway.canbus.codec import InputEncoder
    from gateway.core.stepper import Stepper
    from gateway.daemon.builder import build
    from gateway.files.config import default_config, load_config

    config = default_config() if nvars == 1 else load_config(ROOT / "tests/fixtures/bench16.yaml")
    gw = build(config, mode="frame")
    encoder = InputEncoder(gw.config, gw.db)
    rows = []
    for var in gw.config.variables:
        lo, hi = var.params.range.lower, var.params.range.upper
        mid, span = (lo + hi) / 2, hi - lo
        rows.append([mid + span * d for d in (0.001, -0.001, 0.0005, -0.0005)])
    burst = [f for v, row in enumerate(rows) for f in encoder.encode(v, row)]
    period = gw.settings.period_s
    by_hand = build(gw.config, mode="frame").pipeline
    stepper = Stepper(gw.pipeline, gw.settings, 0.0)
    hand: list[float] = []
    core: list[float] = []
    k = 0
    while len(core) < cycles + BLOCK:  # the first block of each: warm-up
        for _ in range(BLOCK):
            t = (k + 0.3) * period
            t0 = time.perf_counter()
            for f in burst:
                by_hand.feed(f, t)
            if by_hand.ready(t):
                by_hand.step(t)
            hand.append(time.perf_counter() - t0)
            k += 1
        stepper.start(k * period)  # its grid where this block's cycles are
        for _ in range(BLOCK):
            t = (k + 0.3) * period
            t0 = time.perf_counter()
            for f in burst:
                stepper.feed(f, t)
            stepper.close(stepper.deadline)  # stepped on the last frame: nothing to do
            stepper.advance()
            core.append(time.perf_counter() - t0)
            k += 1
    return statistics.median(hand[BLOCK:]), statistics.median(core[BLOCK:]), len(burst)


if __name__ == "__main__":
    sys.exit(main())
