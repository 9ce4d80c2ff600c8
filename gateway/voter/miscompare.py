"""Miscompare detection, paper section 2.3.2.

Both miscompares compare each signal with the *previous* voted value.

Persistent: a first-order low-pass of ``|x_i(k) - voted(k-1)|`` (R-D-1;
exact discretisation ``a = 1 - exp(-Ts / tau)``) with ON/OFF hysteresis. The
filter is retained (not updated, so that it cannot wind up on known-bad data)
while the signal has a flagged or range fault, while the split scenario stands
or a split is confirmed, and before the first vote; Reset has priority and
zeroes it. With exactly two valid signals a fault declared on one fails the
other as well: it is not possible to tell which one is right (R-D-5; the
partner's indication clears when neither has its own indication any more,
then it heals normally).

Instantaneous: evaluated after the consolidation (it needs this cycle's valid
set, R-D-4) for the valid signals with no flagged, range or confirmed
oscillatory fault and no split, only while three or more of them are valid (a
possible oscillatory fault is not a fault yet, 2.3.4: that signal counts and is
checked like the others); it takes the signal out of this cycle's vote and
declares nothing.

Arrays are signal-major, (4, B).
"""

from __future__ import annotations

import numpy as np

from gateway.voter.arrays import PerLane
from gateway.voter.window import count4


def persistent(
    error: np.ndarray,
    hold: np.ndarray | None,
    filt: np.ndarray,
    own: np.ndarray,
    gain: PerLane,
    on: PerLane,
    off: PerLane,
    reset: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Filter and hysteresis: returns (filter, own indication).

    ``hold`` marks the filters retained this cycle (None: none is).
    """
    updated = filt + gain * (error - filt)
    filt = updated if hold is None else np.where(hold, filt, updated)
    if reset is not None:
        filt = np.where(reset, 0.0, filt)
    # ON above the upper threshold, OFF below the lower one, else unchanged
    own = (filt > on) | (own & (filt >= off))
    return filt, own


def two_valid_rule(
    own: np.ndarray,
    valid_prev: np.ndarray,
    pair: np.ndarray,
    partner: np.ndarray,
    reset: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The partner of a failing signal among exactly two valid ones fails too.

    Returns (pair, partner): ``pair`` marks signals failed through their partner,
    ``partner`` the signal (0..3) whose own indication failed them. When both
    trip at once, each is failed through the other as well, so that neither
    comes back while the other still miscompares.
    """
    lanes = np.arange(own.shape[1])
    if np.count_nonzero(pair):
        pair = pair & (own | own[partner, lanes[None, :]])
    two = count4(valid_prev) == 2
    if np.count_nonzero(two) and np.count_nonzero(own & valid_prev):
        first = np.argmax(valid_prev, axis=0)  # the two valid signals of each lane
        last = 3 - np.argmax(valid_prev[::-1], axis=0)
        set_last = two & own[first, lanes]  # `first` tripped: `last` fails through it
        set_first = two & own[last, lanes]
        if np.count_nonzero(set_last) or np.count_nonzero(set_first):
            pair, partner = pair.copy(), partner.copy()
            for sig, src, hit in ((last, first, set_last), (first, last, set_first)):
                pair[sig[hit], lanes[hit]] = True
                partner[sig[hit], lanes[hit]] = src[hit]
    if reset is not None:
        pair = pair & ~reset
    return pair, partner


def instantaneous(
    error: np.ndarray, candidates: np.ndarray, enabled: np.ndarray, threshold: PerLane
) -> np.ndarray:
    """Signals out of this cycle's vote: candidates farther than the threshold."""
    active = enabled & (count4(candidates) >= 3)
    inst: np.ndarray = candidates & active & (error > threshold)
    return inst
