"""Voter bank benchmark: cost per cycle (B = 1) and per lane-cycle (B = 64, 1024, 4096).

The work: a 10-minute, 100 Hz recording with faults (gateway.core.scenario.fault_mix:
spikes, drifts, freezes, in-band oscillations, saturation, out-of-range,
dropouts, NaN, 2-by-2 splits and Resets), voted by B lanes. B = 1 uses the
paper's parameters; B > 1 is a parameter sweep, each lane a different
parameter set over the same recording (the offline sweep use case), so lanes
diverge and the bank cannot take its quiet-lane shortcuts everywhere.

Each run is timed in blocks of cycles; the figure quoted is the median block
(these machines are shared and noisy), with the mean beside it. The oracle
(tests/oracle.py, plain Python, one lane) runs the same recording with the
same parameters and its cost per lane-cycle is given as a ratio. The oracle is
the tests' own file, loaded from its path (its hash is printed), and the voter
is the ``gateway`` package of the tree the script is in (its directory is
printed): to compare two trees, run each tree's own bench/voter.py.

    python bench/voter.py                 # the full 10-minute scenario
    python bench/voter.py --duration 60   # a quicker look
Targets: B = 1 at most 100 us per cycle; B = 4096 at most 300 ns per lane-cycle.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import itertools
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# measure the package of this tree (and not bench/gateway.py, which the script's own
# directory on sys.path would shadow it with)
sys.path.insert(0, str(ROOT))

import gateway  # noqa: E402
from gateway.core.scenario import fault_mix  # noqa: E402
from gateway.files.paramfile import load_params, params_from_mapping  # noqa: E402
from gateway.voter import Params, VoterBank  # noqa: E402

#: the tests' oracle itself, loaded from its file (not a copy, and no sys.path change)
ORACLE = ROOT / "tests" / "oracle.py"

TARGET_B1_US = 100.0
TARGET_B4096_NS = 300.0


def sweep(base: Params, lanes: int) -> list[Params]:
    """``lanes`` distinct parameter sets around ``base`` (a sweep grid, cycled)."""
    m = base.to_mapping()
    grid = itertools.product(
        (1.5, 2.0, 2.5, 3.0),  # instantaneous threshold
        ((1.5, 1.0), (1.2, 0.8), (2.0, 1.2), (1.0, 0.5)),  # persistent ON/OFF
        (0.5, 1.0, 2.0, 4.0),  # filter time constant
        (2.0, 5.0, 10.0, 20.0),  # healing time
        (0.1, 0.2, 0.5, 1.0),  # split persistence
    )
    out = []
    for inst, (on, off), tau, heal, split_s in itertools.islice(itertools.cycle(grid), lanes):
        m["miscompare"].update(
            instant_threshold=inst, persistent_on=on, persistent_off=off, filter_tau_s=tau
        )
        m["consolidation"]["healing_s"] = heal
        m["split"]["persistence_s"] = split_s
        out.append(params_from_mapping(m))
    return out


def time_bank(params: list[Params], sc, block: int) -> tuple[float, float]:
    """(median, mean) seconds per cycle over blocks of ``block`` cycles."""
    lanes = len(params)
    bank = VoterBank(params)
    x = np.ascontiguousarray(np.broadcast_to(sc.values[:, None, :], (len(sc), lanes, 4)))
    v = np.ascontiguousarray(np.broadcast_to(sc.validities[:, None, :], (len(sc), lanes, 4)))
    r = np.ascontiguousarray(np.broadcast_to(sc.reset[:, None], (len(sc), lanes)))
    blocks = []
    step = bank.step
    for k0 in range(0, len(sc), block):
        k1 = min(len(sc), k0 + block)
        t0 = time.perf_counter()
        for k in range(k0, k1):
            step(x[k], v[k], r[k])
        blocks.append((time.perf_counter() - t0) / (k1 - k0))
    return statistics.median(blocks), statistics.fmean(blocks)


def time_oracle(params: Params, sc, cycles: int) -> float:
    """Seconds per cycle of the plain-Python oracle on one lane."""
    spec = importlib.util.spec_from_file_location("quadvote_tests_oracle", ORACLE)
    assert spec is not None and spec.loader is not None
    oracle = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(oracle)
    voter = oracle.OracleVoter(params)
    xs = sc.values[:cycles].tolist()
    vs = sc.validities[:cycles].tolist()
    rs = sc.reset[:cycles].tolist()
    t0 = time.perf_counter()
    for x, v, r in zip(xs, vs, rs):
        voter.step(x, v, r)
    return (time.perf_counter() - t0) / len(xs)


def _ratio(r: float) -> str:
    """The oracle's cost over the bank's: below 10 with two decimals (the oracle wins at B=1)."""
    return f"{r:.2f}x" if r < 10 else f"{r:.0f}x"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="scenario length in s")
    ap.add_argument("--lanes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--block", type=int, default=500, help="cycles per timed block")
    ap.add_argument("--oracle-cycles", type=int, default=20000)
    args = ap.parse_args()

    base = load_params(ROOT / "config" / "params" / "paper.yaml")
    digest = hashlib.sha256(ORACLE.read_bytes()).hexdigest()[:12]
    print(f"voter: {Path(gateway.__file__).parent}; oracle: tests/oracle.py sha256 {digest}")
    sc = fault_mix(duration_s=args.duration, rate_hz=base.rate_hz)
    print(f"scenario: fault_mix, {args.duration:g} s at {base.rate_hz:g} Hz = {len(sc)} cycles")
    oracle_cycles = min(args.oracle_cycles, len(sc))
    oracle = time_oracle(base, sc, oracle_cycles)
    print(f"oracle (plain Python, 1 lane, {oracle_cycles} cycles): {oracle * 1e6:.1f} us/cycle")
    print()
    print(f"{'lanes':>6} {'median/cycle':>14} {'mean/cycle':>12} {'per lane-cycle':>15}"
          f" {'oracle ratio':>13}  target")  # fmt: skip
    ok = True
    for lanes in args.lanes:
        plist = [base] if lanes == 1 else sweep(base, lanes)
        med, mean = time_bank(plist, sc, args.block)
        per_lane = med / lanes
        ratio = oracle / per_lane
        if lanes == 1:
            target = f"<= {TARGET_B1_US:g} us/cycle"
            met = med * 1e6 <= TARGET_B1_US
        elif lanes == 4096:
            target = f"<= {TARGET_B4096_NS:g} ns/lane-cycle"
            met = per_lane * 1e9 <= TARGET_B4096_NS
        else:
            target, met = "", True
        ok &= met
        mark = ("met" if met else "MISSED") if target else ""
        print(
            f"{lanes:>6} {med * 1e6:>11.1f} us {mean * 1e6:>9.1f} us {per_lane * 1e9:>12.0f} ns"
            f" {_ratio(ratio):>13}  {target} {mark}"
        )
    print()
    print("targets met" if ok else "a target was missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
