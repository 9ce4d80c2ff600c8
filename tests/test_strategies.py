"""The shared scenarios reach every module of the voter, not just add noise.

Measured on the bank over a fixed (derandomised) sample of the strategy: each
of flagged, range, persistent miscompare, oscillation, split, re-acquisition and Reset must be
active in at least 20 % of the scenarios, and the common indications must also
clear again, so that the bank-oracle comparison and the properties exercise
the whole of the paper's section 2, not one corner of it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from strategies import Scenario, params_and_scenarios

from gateway.voter import Params, VoterBank

N_EXAMPLES = 200
#: what "active" means for each module: an output it sets, or the Reset input
ACTIVE = {
    "flagged": lambda o, sc: o.flagged.any(),
    "range": lambda o, sc: o.range.any(),
    "miscompare": lambda o, sc: o.miscompare.any(),
    "oscillation": lambda o, sc: o.osc_possible.any() or o.osc.any(),
    "split": lambda o, sc: o.split_suspected.any() or o.split_confirmed.any(),
    "reacquisition": lambda o, sc: o.reacquired.any(),
    "reset": lambda o, sc: any(sc.resets),
}


def _sample() -> tuple[int, Counter[str], Counter[str]]:
    active: Counter[str] = Counter()
    cleared: Counter[str] = Counter()
    count = [0]

    @settings(max_examples=N_EXAMPLES, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(params_and_scenarios(n_cycles=400))
    def collect(ps: tuple[Params, Scenario]) -> None:
        p, sc = ps
        outs = VoterBank(p).run(sc.values, sc.validities, sc.resets)
        o = type("Cols", (), {})()
        for name in ("flagged", "range", "miscompare", "osc_possible", "osc", "inst", "valid",
                     "split_suspected", "split_confirmed", "reacquired", "voted",
                     "faded"):  # fmt: skip
            setattr(o, name, np.array([getattr(x, name)[0] for x in outs]))
        count[0] += 1
        active.update(m for m, f in ACTIVE.items() if f(o, sc))
        if o.inst.any():
            active["inst"] += 1
        if not o.valid.all():
            active["invalid"] += 1
        if (o.faded != o.voted).any():
            active["fading"] += 1
        for key in ("inst", "miscompare", "range", "flagged"):
            a = getattr(o, key).any(axis=1)
            if (a[:-1] & ~a[1:]).any():
                cleared[key] += 1
        v = o.valid.all(axis=1)
        if (~v[:-1] & v[1:]).any():
            cleared["invalid"] += 1

    collect()
    return count[0], active, cleared


def _sample_in_a_fresh_interpreter() -> tuple[int, Counter[str], Counter[str]]:
    """The same derandomised sample, drawn where only this module's imports are loaded.

    Hypothesis mixes constants found in the loaded modules into its draws, so a
    derandomised sample drawn inside the whole suite is not the one drawn alone;
    a fresh interpreter makes the measurement the same in every run.
    """
    code = (
        "import json, test_strategies as t\n"
        "n, a, c = t._sample()\n"
        "print(json.dumps([n, dict(a), dict(c)]))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, check=True)  # fmt: skip
    n, a, c = json.loads(proc.stdout.strip().splitlines()[-1])
    return n, Counter(a), Counter(c)


def test_every_module_active_in_a_fifth_of_the_scenarios():
    n, active, cleared = _sample_in_a_fresh_interpreter()
    assert n == N_EXAMPLES
    rates = {k: active[k] / n for k in (*ACTIVE, "inst", "invalid", "fading")}
    for module in ACTIVE:
        assert rates[module] >= 0.2, (module, rates)
    for key in ("inst", "invalid", "fading"):
        assert rates[key] >= 0.3, (key, rates)
    for key in ("inst", "miscompare", "invalid", "flagged", "range"):
        assert cleared[key] / n >= 0.05, (key, dict(cleared))
