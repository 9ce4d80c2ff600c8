"""Validity consolidation, paper section 2.4.

A signal's consolidated validity is 0 while any of its faults is indicated
(flagged, range, persistent miscompare, oscillatory, confirmed split; not the
instantaneous miscompare) and comes back only after the healing time has
elapsed since all of them were removed. ``persistence_s`` (Table 3's
"detection persistence time" of this module) is how long a fault must be
present before the validity drops; 0 means at once. Reset zeroes the counters
and restores every validity; only a flagged fault, which Reset does not touch
(2.3.1), can fail a signal again in the Reset cycle.

Arrays are signal-major, (4, B).
"""

from __future__ import annotations

import numpy as np

from gateway.voter.arrays import PerLane


def consolidate(
    fault: np.ndarray,
    latched: np.ndarray,
    fault_count: np.ndarray,
    heal_count: np.ndarray,
    persistence: PerLane,
    healing: PerLane,
    reset: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One cycle: returns (latched invalid, fault counter, healing counter)."""
    if reset is not None:
        latched = latched & ~reset
        fault_count = np.where(reset, 0, fault_count)
        heal_count = np.where(reset, 0, heal_count)
    # the counter counts the cycles a fault has been present whatever the persistence
    # (0 included, where the validity drops at once), so that a lane's state does not
    # depend on the other lanes' parameters nor on the parameters it is reloaded with
    fault_count = np.where(fault, fault_count + 1, 0)
    latched = latched | (fault & (fault_count > persistence))
    heal_count = np.where(fault | ~latched, 0, heal_count + 1)
    healed = heal_count > healing
    latched = latched & ~healed
    heal_count = np.where(healed, 0, heal_count)
    return latched, fault_count, heal_count
