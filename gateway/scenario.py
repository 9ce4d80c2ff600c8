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
    """Cycle-by-cycle voter inputs: t (n,), values (n, 4), validities (n, 4), reset (n,)."""

    rate_hz: float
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
