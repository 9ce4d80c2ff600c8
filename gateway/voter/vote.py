"""Calculation of the voted value and its quality, paper section 2.5.

The voted value is the median of the signals used in this cycle: valid
(consolidated), not removed by the instantaneous miscompare, and no split
suspected or confirmed (a suspected split holds the voted value, 2.3.5). For
two signals the median is their mean. With no signal the value is frozen at
its previous value. The quality is the number of signals used (0..4), so a
held value has quality 0: no signal of this cycle supports it.

Arrays are signal-major, (4, B).
"""

from __future__ import annotations

import numpy as np

from gateway.voter.sort4 import sort4
from gateway.voter.window import count4


def median_of_used(values: np.ndarray, used: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Median of the used values per lane (meaningless where ``count`` is 0).

    Unused values sort last as +inf; the median is the middle one of ``count``
    values, or the mean ``0.5*a + 0.5*b`` of the two middle ones.
    """
    s0, s1, s2, s3 = sort4(np.where(used, values, np.inf))
    lo = np.where(count >= 3, s1, s0)
    hi = np.where(count >= 4, s2, np.where(count >= 2, s1, s0))
    return np.where((count & 1) == 1, lo, 0.5 * lo + 0.5 * hi)


def vote(
    values: np.ndarray, used: np.ndarray, voted_prev: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Returns (voted value, quality)."""
    quality = count4(used)
    if (quality == 4).all():
        _, s1, s2, _ = sort4(values)
        return 0.5 * s1 + 0.5 * s2, quality
    voted = np.where(quality > 0, median_of_used(values, used, quality), voted_prev)
    return voted, quality
