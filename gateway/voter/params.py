"""Voter parameters (paper Table 3, section 2.2), frozen and validated once.

The key names are those of NOTES.md's parameter file. Times are given in
seconds and become whole cycles here (``round(T * rate_hz)``, docs/voter.md),
so that the numeric core only ever counts cycles. Derived coefficients (the
miscompare filter gain, the band-pass coefficients) are computed here with
Python floats, once per parameter set.

No YAML here: :func:`Params.from_mapping` takes an already parsed mapping;
``gateway.paramfile`` reads the file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from gateway.errors import ParamsError
from gateway.schema import Section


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
    derived: Derived = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "derived", _derive(self))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str | None = None) -> Params:
        """Validate a parsed parameter file; the error names the key and the value."""
        top = Section(data, source=source, error=ParamsError)
        rate = top.number("rate_hz", gt=0)

        s = top.section("flagged")
        window = s.integer("window_cycles", ge=1)
        min_valid = s.integer("min_valid_cycles", ge=1)
        if min_valid > window:
            raise s.fail("min_valid_cycles", f"must not exceed window_cycles ({window})", min_valid)
        s.done()
        flagged = FlaggedParams(window, min_valid)

        s = top.section("range")
        lower = s.number("lower")
        upper = s.number("upper")
        if not lower < upper:
            raise s.fail("lower", f"must be less than upper ({upper:g})", lower)
        rng = RangeParams(lower, upper, s.number("persistence_s", ge=0))
        s.done()

        s = top.section("miscompare")
        instant = s.number("instant_threshold", gt=0)
        on = s.number("persistent_on", gt=0)
        off = s.number("persistent_off", gt=0)
        if not off < on:
            raise s.fail("persistent_off", f"must be less than persistent_on ({on:g})", off)
        mis = MiscompareParams(instant, on, off, s.number("filter_tau_s", gt=0))
        s.done()

        s = top.section("oscillation")
        low = s.number("band_low_rad_s", gt=0)
        high = s.number("band_high_rad_s", gt=0)
        if not low < high:
            raise s.fail("band_low_rad_s", f"must be less than band_high_rad_s ({high:g})", low)
        nyquist = math.pi * rate
        if not high < nyquist:
            raise s.fail(
                "band_high_rad_s",
                f"must be below the Nyquist frequency pi*rate_hz ({nyquist:g} rad/s)",
                high,
            )
        amp = s.number("amplitude_threshold", gt=0)
        window_s = s.number("window_s", gt=0)
        if window_s * low < 2 * math.pi:
            raise s.fail(
                "window_s",
                f"must hold at least one cycle of band_low_rad_s (>= {2 * math.pi / low:g} s)",
                window_s,
            )
        osc = OscillationParams(low, high, amp, window_s, s.number("confirm_s", ge=0))
        s.done()

        s = top.section("split")
        small = s.number("small_threshold", gt=0)
        large = s.number("large_threshold", gt=0)
        if not small < large:
            raise s.fail("small_threshold", f"must be less than large_threshold ({large:g})", small)
        split = SplitParams(small, large, s.number("persistence_s", ge=0))
        s.done()

        s = top.section("consolidation")
        cons = ConsolidationParams(s.number("healing_s", ge=0), s.number("persistence_s", ge=0))
        s.done()

        s = top.section("fading")
        fad = FadingParams(s.number("transition_s", ge=0))
        s.done()
        top.done()
        return cls(rate, flagged, rng, mis, osc, split, cons, fad)

    def to_mapping(self) -> dict[str, Any]:
        """The parameter file's mapping (round-trips through :meth:`from_mapping`)."""
        out: dict[str, Any] = {"rate_hz": self.rate_hz}
        for name in (
            "flagged",
            "range",
            "miscompare",
            "oscillation",
            "split",
            "consolidation",
            "fading",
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
        miscompare_gain=1.0 - math.exp(-ts / p.miscompare.filter_tau_s),
        fade_step=fade_step,
        bp_b0=b0,
        bp_b2=-b0,
        bp_a1=2 * (w0 * w0 - c * c) / d,
        bp_a2=(c * c - bw * c + w0 * w0) / d,
    )
