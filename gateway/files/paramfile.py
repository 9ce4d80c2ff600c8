"""The voter parameter file: YAML read and validated into a frozen :class:`Params`.

The schema (every key of the paper's Table 3, in seconds, Hz and rad/s, all required,
and the optional ``reacquisition`` section of R-D-21) is in docs/voter.md. This is the
edge: the voter itself (:mod:`gateway.voter`) never reads a file nor imports the schema
helpers, so that it stays pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gateway.errors import ParamsError
from gateway.files.schema import Section
from gateway.files.yamlfile import read_yaml
from gateway.voter.params import (
    REACQUISITION_TIME_S,
    ConsolidationParams,
    FadingParams,
    FlaggedParams,
    MiscompareParams,
    OscillationParams,
    Params,
    RangeParams,
    ReacquisitionParams,
    SplitParams,
)


def load_params(path: str | Path) -> Params:
    """Read and validate one parameter file; nothing runs on a bad one."""
    return params_from_mapping(read_yaml(path, ParamsError), source=str(path))


def params_from_mapping(data: Mapping[str, Any], source: str | None = None) -> Params:
    """Validate a parsed parameter file; the error names the file, the key and the value."""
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

    # not in the paper (R-D-21): optional, so that a file of the paper's keys alone
    # re-acquires with the defaults
    s = top.section("reacquisition", {})
    reacq = ReacquisitionParams(
        s.boolean("enabled", True), s.number("time_s", REACQUISITION_TIME_S, ge=0)
    )
    s.done()
    top.done()
    return Params(rate, flagged, rng, mis, osc, split, cons, fad, reacq)
