"""2-by-2 split detection, paper section 2.3.5.

The three conditions of 2.3.5 for unordered signals: (1) all four valid with
respect to flagged, range, oscillatory and persistent-miscompare faults;
(2) every signal at least ``large_threshold / 2`` from the median of the four
(the two middle signals are at least ``large_threshold`` apart); (3) the
largest of these distances exceeds the smallest by at most
``small_threshold`` (each pair is tight).

Two steps in the bank's cycle (docs/voter.md steps 4 and 6b, R-D-13):
:func:`scenario` checks conditions 2 and 3 on four signals valid as the cycle
starts (restored by a Reset) with no flagged or range fault, early enough to
retain the miscompare filters; :func:`persistence` then raises the suspicion
if none of the four has an oscillatory or persistent miscompare fault in this
same cycle, and confirms it after ``persistence_s``. Meanwhile the voted value
is held (:mod:`gateway.voter.vote`). A confirmed split fails all four signals
and is never healed: only Reset clears it, and its counter (2.3.5, 2.4, R-D-6);
a split still standing in a Reset cycle is suspected again at once, and
confirmed only once Reset is 0 again (at once then with a persistence of 0).

Arrays are signal-major, (4, B); results are per lane, (B,).
"""

from __future__ import annotations

import numpy as np

from gateway.voter.arrays import PerLane
from gateway.voter.sort4 import mean2, sort4


def median4(sample: np.ndarray) -> np.ndarray:
    """Median of four values per lane: the mean of the two middle ones."""
    _, s1, s2, _ = sort4(sample)
    return mean2(s1, s2)


def scenario(
    sample: np.ndarray, all4: np.ndarray, large_half: PerLane, small: PerLane
) -> np.ndarray:
    """Conditions 2 and 3 on the lanes where ``all4`` holds (condition 1's basis): (B,) bool."""
    d = np.abs(sample - median4(sample))
    dmin = np.minimum.reduce(d, axis=0)
    cond: np.ndarray = all4 & (dmin >= large_half) & (np.maximum.reduce(d, axis=0) - dmin <= small)
    return cond


def persistence(
    cond: np.ndarray,
    counter: np.ndarray,
    confirmed: np.ndarray,
    cycles: PerLane,
    reset: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One cycle: returns (suspected, confirmed, counter), all (B,).

    ``confirmed`` is the previous cycle's, already cleared where Reset is 1.
    Reset zeroes the counter first; a scenario still standing is then counted
    (suspected again, the voted value held) in the Reset cycle itself, but not
    confirmed in it, whatever the persistence: Reset removes the indication in
    every cycle it is active (2.3.5, 2.4).
    """
    if reset is not None:
        counter = np.where(reset, 0, counter)
    counter = np.where(cond, counter + 1, 0)
    due = cond & (counter > cycles)
    if reset is not None:
        due = due & ~reset
    confirmed = confirmed | due
    return cond & ~confirmed, confirmed, counter
