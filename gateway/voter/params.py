"""Voter parameters (paper Table 3, section 2.2), frozen.

The field names are the parameter file's keys (docs/config.md). Times are given
in seconds and become whole cycles here (``round(T * rate_hz)``, docs/voter.md),
so that the numeric core only ever counts cycles. Derived coefficients (the
miscompare filter gain, the band-pass coefficients) are computed here with
Python floats, once per parameter set.

No file and no schema here, so that the voter stays pure numpy: the parameter
file is read and validated at the edge, by :mod:`gateway.files.paramfile`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


def cycles(seconds: float, rate_hz: float) -> int:
    """A time in seconds as a whole number of execution cycles."""
    return round(seconds * rate_hz)


@dataclass(frozen=True)
class FlaggedParams:
    """2.3.1: moving window of input validities."""

    window_cycles: int
    min_valid_cycles: int


@dataclass(frozen=True)
class RangeParams:
    """2.3.3: inclusive limits and the declaration persistence."""

    lower: float
    upper: float
    persistence_s: float


@dataclass(frozen=True)
class MiscompareParams:
    """2.3.2: instantaneous threshold, persistent ON/OFF and the filter time constant."""

    instant_threshold: float
    persistent_on: float
    persistent_off: float
    filter_tau_s: float


@dataclass(frozen=True)
class OscillationParams:
    """2.3.4: band, amplitude threshold, sliding window, confirmation time."""

    band_low_rad_s: float
    band_high_rad_s: float
    amplitude_threshold: float
    window_s: float
    confirm_s: float


@dataclass(frozen=True)
class SplitParams:
    """2.3.5: pair (small) and pair-distance (large) thresholds, persistence."""

    small_threshold: float
    large_threshold: float
    persistence_s: float


@dataclass(frozen=True)
class ConsolidationParams:
    """2.4: healing time and the (Table 3) detection persistence."""

    healing_s: float
    persistence_s: float


@dataclass(frozen=True)
class FadingParams:
    """2.6: transition time of Eq. (1)."""

    transition_s: float


@dataclass(frozen=True)
class ReacquisitionParams:
    """R-D-21 (not in the paper): after every input validity has been 0 for longer than
    ``time_s``, the next cycle with a valid signal starts as at power-on."""

    enabled: bool
    time_s: float


#: the default re-acquisition time: five times the longest total outage the flagged
#: window of the project's parameter files absorbs (10 cycles, 8 valid needed: 2 cycles at
#: 100 Hz) and as long as that window, so that a glitch the window rides through never
#: restarts the voter, while any outage that has flagged every signal is soon a restart
#: (docs/voter.md, "Re-acquisition after a total outage")
REACQUISITION_TIME_S = 0.1


@dataclass(frozen=True)
class Derived:
    """Cycle counts and coefficients the core uses, derived once from the seconds."""

    ts: float
    range_cycles: int
    osc_window_cycles: int
    osc_half_cycles: int
    osc_confirm_cycles: int
    split_cycles: int
    healing_cycles: int
    consolidation_cycles: int
    reacquisition_cycles: int
    miscompare_gain: float
    fade_step: float
    bp_b0: float
    bp_b2: float
    bp_a1: float
    bp_a2: float


@dataclass(frozen=True)
class Params:
    """One complete, valid voter parameter set."""

    rate_hz: float
    flagged: FlaggedParams
    range: RangeParams
    miscompare: MiscompareParams
    oscillation: OscillationParams
    split: SplitParams
    consolidation: ConsolidationParams
    fading: FadingParams
    reacquisition: ReacquisitionParams
    derived: Derived = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "derived", _derive(self))

    def to_mapping(self) -> dict[str, Any]:
        """The parameter file's mapping (round-trips through ``gateway.files.paramfile``)."""
        out: dict[str, Any] = {"rate_hz": self.rate_hz}
        for name in (
            "flagged",
            "range",
            "miscompare",
            "oscillation",
            "split",
            "consolidation",
            "fading",
            "reacquisition",
        ):
            out[name] = dict(vars(getattr(self, name)))
        return out


def _derive(p: Params) -> Derived:
    ts = 1.0 / p.rate_hz
    o = p.oscillation
    w0 = math.sqrt(o.band_low_rad_s * o.band_high_rad_s)
    bw = o.band_high_rad_s - o.band_low_rad_s
    c = w0 / math.tan(w0 * ts / 2)
    d = c * c + bw * c + w0 * w0
    b0 = bw * c / d
    fade_step = ts / p.fading.transition_s if p.fading.transition_s > 0 else math.inf
    return Derived(
        ts=ts,
        range_cycles=cycles(p.range.persistence_s, p.rate_hz),
        osc_window_cycles=max(1, cycles(o.window_s, p.rate_hz)),
        osc_half_cycles=2 * math.floor(o.window_s * o.band_low_rad_s / (2 * math.pi)),
        osc_confirm_cycles=cycles(o.confirm_s, p.rate_hz),
        split_cycles=cycles(p.split.persistence_s, p.rate_hz),
        healing_cycles=cycles(p.consolidation.healing_s, p.rate_hz),
        consolidation_cycles=cycles(p.consolidation.persistence_s, p.rate_hz),
        reacquisition_cycles=cycles(p.reacquisition.time_s, p.rate_hz),
        miscompare_gain=1.0 - math.exp(-ts / p.miscompare.filter_tau_s),
        fade_step=fade_step,
        bp_b0=b0,
        bp_b2=-b0,
        bp_a1=2 * (w0 * w0 - c * c) / d,
        bp_a2=(c * c - bw * c + w0 * w0) / d,
    )
