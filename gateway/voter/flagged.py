"""Flagged faults detection, paper section 2.3.1.

The input validity goes through a moving window of ``window_cycles`` cycles:
the signal is flagged while fewer than ``min_valid_cycles`` of them are 1. A
non-finite sample counts as validity 0 (docs/voter.md step 1). The held value
(a sample with validity 0 is discarded) is done together with the range check
in :mod:`gateway.voter.range`, which also discards out-of-range samples. A
signal that has never had an accepted sample is flagged as well: there is
nothing to hold. Reset has no effect here (2.3.1, R-D-8).

The total outage (R-D-21, not in the paper): the cycles in a row in which every
input validity of a lane is 0. Longer than the re-acquisition time, the first
cycle with a valid signal starts that lane as at power-on (the bank restores
it): the held values (2.3.1) and the frozen vote (2.5) that the miscompare
compares with (2.3.2) are then older than the outage and measure nothing. Like
the window, it counts input validities: Reset does not touch it.

Arrays are signal-major, (4, B).
"""

from __future__ import annotations

import numpy as np

from gateway.voter.arrays import PerLane
from gateway.voter.window import SlidingCount


def input_validity(x: np.ndarray, iv: np.ndarray) -> np.ndarray:
    """Validity as the window sees it: a NaN or infinite sample is invalid."""
    ivf: np.ndarray = iv & np.isfinite(x)
    return ivf


def update_window(window: SlidingCount, ivf: np.ndarray) -> np.ndarray:
    """Push this cycle's validities; return the count of ones in each window."""
    return window.push(ivf)


def outage(any_valid: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Cycles in a row with every input validity 0, per lane, this cycle included."""
    counted: np.ndarray = np.where(any_valid, 0, count + 1)
    return counted


def reacquire(any_valid: np.ndarray, count: np.ndarray, cycles: PerLane) -> np.ndarray:
    """The lanes that start as at power-on: a valid signal after an outage of more than
    ``cycles`` cycles (``count``: the outage before this cycle)."""
    restart: np.ndarray = any_valid & (count > cycles)
    return restart


def indicate(count: np.ndarray, min_valid: PerLane, no_value: np.ndarray) -> np.ndarray:
    """The flagged fault: too few valid inputs in the window, or no value ever."""
    flagged: np.ndarray = (count < min_valid) | no_value
    return flagged
