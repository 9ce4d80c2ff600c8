"""Input scenarios for the voter: the paper's section 4 test, rebuilt from its text.

Section 4 gives the four inputs in words (its Fig. 2 is not in the text):
initial values 3.4, 3.2, 3.0, 2.9; at 4.5 s a short spurious peak on signal 2;
from 5 s a drift of signal 2 reaching 8.0 at 9 s, where it recovers to 3.2; from
12.5 s an oscillation of signal 3 with amplitude 2.5 at 1 rad/s (below the
4..49 rad/s band); at 30 s signal 1 freezes at zero; at 35 s signal 2
saturates at the upper limit 10. All input validities stay 1, no Reset.
The peak's height and width are not given: 3.0 above the signal for 0.1 s
trips the instantaneous miscompare (threshold 2) and is too short for the
persistent one, as the paper reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Scenario:
    """Cycle-by-cycle voter inputs: t (n,), values (n, 4), validities (n, 4), reset (n,).

    ``rate_hz`` is None where the source does not say (a CSV file: one row per cycle).
    """

    rate_hz: float | None
    t: np.ndarray
    values: np.ndarray
    validities: np.ndarray
    reset: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


#: the paper's section 4 events (time in s) used by the demo and the tests
PAPER_EVENTS = {
    "spike_start": 4.5,
    "spike_s": 0.1,
    "spike_height": 3.0,
    "drift_start": 5.0,
    "drift_end": 9.0,
    "drift_top": 8.0,
    "osc_start": 12.5,
    "osc_amplitude": 2.5,
    "osc_rad_s": 1.0,
    "freeze": 30.0,
    "saturate": 35.0,
    "upper_limit": 10.0,
}


def paper_section4(rate_hz: float = 100.0, duration_s: float = 40.0) -> Scenario:
    """The section 4 inputs sampled at ``rate_hz`` for ``duration_s`` seconds."""
    e = PAPER_EVENTS
    n = round(duration_s * rate_hz)
    # t from integer cycle numbers, so that event boundaries fall on exact cycles
    k = np.arange(n)
    t = k / rate_hz
    s = np.empty((n, 4))
    s[:, 0] = np.where(k < round(e["freeze"] * rate_hz), 3.4, 0.0)

    s2 = np.full(n, 3.2)
    k_spike = round(e["spike_start"] * rate_hz)
    s2[k_spike : k_spike + round(e["spike_s"] * rate_hz)] += e["spike_height"]
    k0, k1 = round(e["drift_start"] * rate_hz), round(e["drift_end"] * rate_hz)
    s2[k0:k1] = 3.2 + (e["drift_top"] - 3.2) * (k[k0:k1] - k0) / (k1 - k0)
    s2[k >= round(e["saturate"] * rate_hz)] = e["upper_limit"]
    s[:, 1] = s2

    k_osc = round(e["osc_start"] * rate_hz)
    phase = e["osc_rad_s"] * (k - k_osc) / rate_hz
    s[:, 2] = np.where(k >= k_osc, 3.0 + e["osc_amplitude"] * np.sin(phase), 3.0)
    s[:, 3] = 2.9
    return Scenario(
        rate_hz=rate_hz,
        t=t,
        values=s,
        validities=np.ones((n, 4), dtype=bool),
        reset=np.zeros(n, dtype=bool),
    )


#: the faults :func:`fault_mix` cycles through, one every ``period_s``
FAULT_KINDS = (
    "spike",
    "drift",
    "freeze",
    "oscillation",
    "saturation",
    "out_of_range",
    "dropout",
    "nan",
    "split",
    "reset",
)


def fault_mix(
    duration_s: float = 600.0,
    rate_hz: float = 100.0,
    period_s: float = 20.0,
    seed: int = 0,
    upper: float = 10.0,
) -> Scenario:
    """A long run of a slowly moving variable seen by four noisy sensors, with faults.

    Every ``period_s`` one fault of :data:`FAULT_KINDS` (in turn) hits a random
    signal for a few seconds; every tenth slot is a Reset pulse, which also
    clears what the previous faults left latched. Deterministic for a seed.
    """
    rng = np.random.default_rng(seed)
    n = round(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    truth = 3.0 + 1.5 * np.sin(2 * np.pi * t / 60.0)
    x = truth[:, None] + rng.normal(0.0, 0.02, size=(n, 4)) + np.array([0.1, 0.0, -0.05, 0.05])
    valid = np.ones((n, 4), dtype=bool)
    reset = np.zeros(n, dtype=bool)
    slot = round(period_s * rate_hz)
    for j, k0 in enumerate(range(slot // 2, n, slot)):
        kind = FAULT_KINDS[j % len(FAULT_KINDS)]
        i = int(rng.integers(4))
        length = int(rng.integers(int(2 * rate_hz), int(6 * rate_hz)))
        k1 = min(n, k0 + length)
        seg = slice(k0, k1)
        tt = t[seg] - t[k0]
        if kind == "spike":
            x[k0 : k0 + max(1, round(0.05 * rate_hz)), i] += 4.0
        elif kind == "drift":
            x[seg, i] += 1.5 * tt
        elif kind == "freeze":
            x[seg, i] = 0.0
        elif kind == "oscillation":
            x[seg, i] += 2.0 * np.sin(15.0 * tt)
        elif kind == "saturation":
            x[seg, i] = upper
        elif kind == "out_of_range":
            x[seg, i] = upper + 5.0
        elif kind == "dropout":
            valid[seg, i] = rng.random(k1 - k0) < 0.5
        elif kind == "nan":
            x[k0 : k0 + round(0.5 * rate_hz), i] = np.nan
        elif kind == "split":
            x[seg, :2] -= 1.5
            x[seg, 2:] += 1.5
        elif kind == "reset":
            reset[k0] = True
    return Scenario(rate_hz=rate_hz, t=t, values=x, validities=valid, reset=reset)
