"""Shared Hypothesis strategies: voter parameter sets and fault scenarios.

Parameters are drawn small (rates 50/100/200 Hz, windows and times of a few
tenths of a second) so that faults are declared *and* cleared within a few
hundred cycles. A scenario is a base trajectory per signal (a common constant
or slow sine plus a small per-signal bias and noise) with faults injected on
random signals over random intervals, sized from the parameter set (fault
amplitudes around the thresholds, oscillations inside and outside the band),
plus occasional Reset pulses. Bulk noise comes from a seeded ``random.Random``
so that drawing stays fast; the fault list itself is drawn by Hypothesis and
shrinks.

Random faults alone reach the oscillation and split modules in about 1 % of
scenarios, so each scenario also aims at each of the modules of :data:`MODULES`
with a probability of 40 to 55 %, with a fault sized from the parameter set to make
that module act (:func:`aimed_fault`). tests/test_strategies.py measures that
each of them is active in at least 20 % of the scenarios.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any

from hypothesis import strategies as st

from gateway.files.paramfile import params_from_mapping
from gateway.voter.params import Params

FAULT_KINDS = (
    "spike",
    "drift",
    "freeze",
    "osc_in",
    "osc_out",
    "osc_all",
    "saturate",
    "out_of_range",
    "dropout_short",
    "dropout_long",
    "dropout_two",
    "nonfinite",
    "split",
    "offset",
    "outage",
)
#: Draw weights: the kinds that need long intervals or a lucky combination come more often.
_WEIGHTED_KINDS = (
    *FAULT_KINDS,
    "osc_in",
    "osc_in",
    "out_of_range",
    "dropout_two",
    "drift",
    "split",
)


@dataclass(frozen=True)
class Fault:
    """One injected fault: what, on which signals, from which cycle, for how long."""

    kind: str
    signals: tuple[int, ...]
    start: int
    length: int
    magnitude: float
    freq_rad_s: float = 0.0


@dataclass
class Scenario:
    """Inputs for ``n`` cycles, plus the faults that built them (for failure messages)."""

    values: list[list[float]]
    validities: list[list[bool]]
    resets: list[bool]
    faults: list[Fault] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.resets)


def _round2(x: float) -> float:
    return round(x, 2)


@st.composite
def params_mappings(draw: st.DrawFn) -> dict[str, Any]:
    """A parameter file's mapping (docs/voter.md) that passes every parameter check."""
    rate = draw(st.sampled_from([50, 100, 200]))
    window = draw(st.integers(1, 10))
    min_valid = draw(st.integers(1, window))
    lower = float(draw(st.integers(-12, -6)))
    upper = float(draw(st.integers(6, 12)))
    times = st.sampled_from([0.0, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3])

    instant = _round2(draw(st.floats(0.5, 3.0)))
    on = _round2(draw(st.floats(0.3, 2.0)))
    off = _round2(on * draw(st.floats(0.3, 0.9)))
    if not off < on or off <= 0:
        off = on / 2
    tau = draw(st.sampled_from([0.02, 0.05, 0.1, 0.2, 0.5, 1.0]))

    band_low = float(draw(st.sampled_from([12.0, 16.0, 20.0, 25.0, 30.0])))
    nyquist = math.pi * rate
    band_high = min(band_low * draw(st.sampled_from([2.0, 3.0, 5.0, 8.0])), 0.8 * nyquist)
    # window_s * band_low >= 2 pi: one to three cycles of the lowest frequency
    cycles_in_window = draw(st.sampled_from([1.0, 1.2, 1.6, 2.1]))
    window_s = math.ceil(cycles_in_window * 2 * math.pi / band_low * 100) / 100
    amp_thr = _round2(draw(st.floats(0.2, 1.5)))

    small = _round2(draw(st.floats(0.1, 0.5)))
    large = _round2(draw(st.floats(1.0, 4.0)))

    return {
        "rate_hz": rate,
        "flagged": {"window_cycles": window, "min_valid_cycles": min_valid},
        "range": {"lower": lower, "upper": upper, "persistence_s": draw(times)},
        "miscompare": {
            "instant_threshold": instant,
            "persistent_on": on,
            "persistent_off": off,
            "filter_tau_s": tau,
        },
        "oscillation": {
            "band_low_rad_s": band_low,
            "band_high_rad_s": band_high,
            "amplitude_threshold": amp_thr,
            "window_s": window_s,
            "confirm_s": draw(st.sampled_from([0.0, 0.02, 0.05, 0.1, 0.2, 0.3])),
        },
        "split": {
            "small_threshold": small,
            "large_threshold": large,
            "persistence_s": draw(times),
        },
        "consolidation": {
            "healing_s": draw(st.sampled_from([0.0, 0.01, 0.05, 0.1, 0.2, 0.3, 0.5])),
            "persistence_s": draw(st.sampled_from([0.0, 0.0, 0.0, 0.01, 0.05, 0.1])),
        },
        "fading": {"transition_s": draw(times)},
        "reacquisition": {
            "enabled": draw(_sometimes(80)),
            "time_s": draw(st.sampled_from([0.0, 0.01, 0.05, 0.1, 0.2])),
        },
    }


def params() -> st.SearchStrategy[Params]:
    """Valid :class:`Params`, built through ``params_from_mapping`` like a parameter file."""
    return params_mappings().map(params_from_mapping)


@st.composite
def faults(draw: st.DrawFn, p: Params, n_cycles: int) -> Fault:
    """One fault sized from the parameter set ``p``."""
    kind = draw(st.sampled_from(_WEIGHTED_KINDS))
    rate = p.rate_hz
    sig = draw(st.integers(0, 3))
    signals: tuple[int, ...] = (sig,)
    mag = 0.0
    freq = 0.0
    mis = p.miscompare
    osc = p.oscillation
    if kind == "spike":
        length = draw(st.integers(1, 4))
        mag = draw(st.sampled_from([-1, 1])) * mis.instant_threshold * draw(st.floats(0.8, 3.0))
    elif kind in ("drift", "offset"):
        length = draw(st.integers(5, 250))
        mag = draw(st.sampled_from([-1, 1])) * draw(
            st.floats(0.5, 2.5) | st.just(mis.instant_threshold * 1.5)
        )
    elif kind == "freeze":
        length = draw(st.integers(5, 250))
        mag = float(draw(st.sampled_from([math.nan, 0.0, -3.0, 4.0])))  # nan: hold
    elif kind in ("osc_in", "osc_all"):
        length = draw(st.integers(int(osc.window_s * rate), int(osc.window_s * rate) + 250))
        mag = osc.amplitude_threshold * draw(st.floats(0.7, 3.0))
        lo, hi = osc.band_low_rad_s, osc.band_high_rad_s
        freq = lo * (hi / lo) ** draw(st.floats(0.05, 0.95))
        if kind == "osc_all":
            signals = (0, 1, 2, 3)
    elif kind == "osc_out":
        length = draw(st.integers(50, 300))
        mag = osc.amplitude_threshold * draw(st.floats(0.7, 3.0))
        below = osc.band_low_rad_s * draw(st.floats(0.1, 0.4))
        above = min(osc.band_high_rad_s * draw(st.floats(2.5, 6.0)), 0.9 * math.pi * rate)
        freq = draw(st.sampled_from([below, above]))
    elif kind in ("saturate", "out_of_range"):
        length = draw(st.integers(1, 150))
        mag = float(draw(st.sampled_from([-1, 1])))
    elif kind == "dropout_short":
        length = draw(st.integers(1, p.flagged.window_cycles + 2))
    elif kind == "dropout_long":
        length = draw(st.integers(10, 150))
    elif kind == "dropout_two":
        length = draw(st.integers(30, 250))
        signals = tuple(draw(st.permutations([0, 1, 2, 3]))[:2])
    elif kind == "nonfinite":
        length = draw(st.integers(1, 6))
        mag = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "outage":
        length = draw(st.integers(1, 150))
        signals = (0, 1, 2, 3)
        mag = draw(st.sampled_from([0.0, 1.0, -1.0])) * mis.persistent_on * draw(st.floats(1, 3))
    else:  # split
        length = draw(st.integers(5, 200))
        first = draw(st.permutations([0, 1, 2, 3]))
        signals = tuple(first)  # first two get +d, last two -d
        mag = p.split.large_threshold / 2 * draw(st.floats(0.9, 1.6))
    # mostly a fault that ends inside the scenario (so that it can clear), sometimes not
    latest = n_cycles - length - 10 if draw(st.booleans()) else n_cycles - 5
    start = draw(st.integers(0, max(0, latest)))
    return Fault(kind, signals, start, length, mag, freq)


def _apply(f: Fault, p: Params, x: list[list[float]], v: list[list[bool]], rng: random.Random):
    """Inject one fault into the value and validity arrays, in place."""
    n = len(x)
    ts = 1.0 / p.rate_hz
    end = min(n, f.start + f.length)
    for k in range(f.start, end):
        j = k - f.start
        for pos, i in enumerate(f.signals):
            if f.kind in ("spike", "offset"):
                x[k][i] += f.magnitude
            elif f.kind == "drift":
                x[k][i] += f.magnitude * (j + 1) / f.length
            elif f.kind == "freeze":
                x[k][i] = x[f.start][i] if math.isnan(f.magnitude) else f.magnitude
            elif f.kind in ("osc_in", "osc_out"):
                x[k][i] += f.magnitude * math.sin(f.freq_rad_s * j * ts)
            elif f.kind == "osc_all":
                # the real variable oscillates: every signal, slightly delayed
                x[k][i] += f.magnitude * math.sin(f.freq_rad_s * (j * ts - 0.01 * pos))
            elif f.kind == "saturate":
                x[k][i] = p.range.upper if f.magnitude > 0 else p.range.lower
            elif f.kind == "out_of_range":
                over = 0.5 + 3.0 * rng.random()
                x[k][i] = p.range.upper + over if f.magnitude > 0 else p.range.lower - over
            elif f.kind in ("dropout_short", "dropout_long", "dropout_two"):
                v[k][i] = False
                if rng.random() < 0.5:
                    x[k][i] = 1e6 * rng.random()  # garbage behind an invalid flag
            elif f.kind == "nonfinite":
                x[k][i] = f.magnitude
                v[k][i] = rng.random() < 0.7
            elif f.kind == "split":
                x[k][i] += f.magnitude if pos < 2 else -f.magnitude
            elif f.kind == "outage":
                v[k][i] = False  # every signal: the frame carrying them all is gone
                if rng.random() < 0.5:
                    x[k][i] = 1e6 * rng.random()
    if f.kind == "outage":
        for k in range(end, n):  # the variable moved meanwhile
            for i in f.signals:
                x[k][i] += f.magnitude


#: the modules every scenario may aim at: each in about 40 % of scenarios (55 % for the
#: split and the oscillation, which other faults of the same scenario often mask)
MODULES = ("flagged", "range", "miscompare", "oscillation", "split", "reacquisition", "reset")


def _sometimes(percent: int) -> st.SearchStrategy[bool]:
    """True in about ``percent`` % of draws (a plain ``booleans()`` shrinks towards False)."""
    return st.integers(0, 99).map(lambda v: v < percent)


@st.composite
def aimed_fault(draw: st.DrawFn, module: str, p: Params, n_cycles: int) -> Fault | None:
    """A fault sized to make ``module`` act (None for Reset, which is not a fault).

    Random faults (:func:`faults`) reach the rare modules (oscillation, split) in
    about 1 % of scenarios; these are sized from the parameter set so that the
    module's condition holds for longer than its persistence.
    """
    rate = p.rate_hz
    sig = draw(st.integers(0, 3))
    margin = draw(st.integers(10, 60))
    if module == "flagged":
        kind, mag, freq = "dropout_long", 0.0, 0.0
        length = p.flagged.window_cycles + margin
        signals: tuple[int, ...] = (sig,)
    elif module == "range":
        kind, freq = "out_of_range", 0.0
        mag = float(draw(st.sampled_from([-1, 1])))
        length = round(p.range.persistence_s * rate) + margin
        signals = (sig,)
    elif module == "miscompare":
        kind, freq = "offset", 0.0
        mag = draw(st.sampled_from([-1, 1])) * p.miscompare.persistent_on * draw(st.floats(2, 4))
        length = round(3 * p.miscompare.filter_tau_s * rate) + margin
        signals = (sig,)
    elif module == "oscillation":
        kind = "osc_in"
        o = p.oscillation
        lo, hi = o.band_low_rad_s, o.band_high_rad_s
        freq = math.sqrt(lo * hi) * (hi / lo) ** draw(st.floats(-0.1, 0.1))  # near the centre
        mag = o.amplitude_threshold * draw(st.floats(1.6, 2.5))
        length = round((o.window_s + o.confirm_s) * rate) + 20 + margin
        signals = (sig,)
    elif module == "split":
        kind, freq = "split", 0.0
        mag = p.split.large_threshold / 2 * draw(st.floats(1.1, 1.5))
        length = round(p.split.persistence_s * rate) + margin
        signals = tuple(draw(st.permutations([0, 1, 2, 3])))
    elif module == "reacquisition":
        kind, freq = "outage", 0.0
        mag = draw(st.sampled_from([-1, 1])) * p.miscompare.persistent_on * draw(st.floats(1, 3))
        length = round(p.reacquisition.time_s * rate) + margin
        signals = (0, 1, 2, 3)
    else:
        return None
    length = min(length, n_cycles - 10)
    start = draw(st.integers(0, max(0, n_cycles - length - 5)))
    return Fault(kind, signals, start, length, mag, freq)


@st.composite
def scenarios(
    draw: st.DrawFn,
    n_cycles: int = 400,
    params: Params | None = None,
    max_faults: int = 6,
) -> Scenario:
    """A fault scenario of ``n_cycles`` cycles for the parameter set ``params``.

    Without ``params`` the paper's section 4 scale is assumed (thresholds of a
    few units); pass the lane's parameters to size the faults from them.
    """
    p = params if params is not None else draw(params_mappings().map(params_from_mapping))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = random.Random(seed)
    ts = 1.0 / p.rate_hz

    # base trajectory: a common truth, constant or a slow sine below the band
    level = draw(st.sampled_from([0.0, 1.0, 3.0, -2.5]))
    slow = draw(st.booleans())
    slow_amp = draw(st.floats(0.0, 1.5)) if slow else 0.0
    slow_w = p.oscillation.band_low_rad_s * draw(st.floats(0.02, 0.15))
    # per-signal bias and noise, small compared with the split pair threshold
    spread = draw(st.sampled_from([0.0, 0.2, 0.5])) * p.split.small_threshold
    biases = [spread * (2 * rng.random() - 1) for _ in range(4)]
    noise = draw(st.sampled_from([0.0, 0.0, 0.02, 0.1])) * min(
        p.split.small_threshold, p.oscillation.amplitude_threshold
    )

    values: list[list[float]] = []
    for k in range(n_cycles):
        truth = level + slow_amp * math.sin(slow_w * k * ts)
        values.append([truth + biases[i] + noise * (2 * rng.random() - 1) for i in range(4)])
    validities = [[True] * 4 for _ in range(n_cycles)]

    # the split and the oscillation need the others quiet too: aimed at more often
    aimed = [m for m in MODULES if draw(_sometimes(55 if m in ("split", "oscillation") else 40))]
    fault_list = [f for m in aimed if (f := draw(aimed_fault(m, p, n_cycles))) is not None]
    fault_list += draw(st.lists(faults(p, n_cycles), min_size=1, max_size=max_faults))
    # apply value-shaping faults first, then the ones that overwrite values
    order = {
        "offset": 0,
        "drift": 0,
        "osc_in": 0,
        "osc_out": 0,
        "osc_all": 0,
        "split": 0,
        "outage": 0,
        "spike": 1,
        "freeze": 2,
        "saturate": 2,
        "out_of_range": 2,
        "dropout_short": 3,
        "dropout_long": 3,
        "dropout_two": 3,
        "nonfinite": 3,
    }
    for f in sorted(fault_list, key=lambda f: order[f.kind]):
        _apply(f, p, values, validities, rng)

    resets = [False] * n_cycles
    n_resets = draw(st.sampled_from([0, 0, 1, 2, 3]))
    if "reset" in aimed:
        n_resets = max(n_resets, 1)
    for _ in range(n_resets):
        k0 = draw(st.integers(0, n_cycles - 1))
        for k in range(k0, min(n_cycles, k0 + draw(st.integers(1, 3)))):
            resets[k] = True
    return Scenario(values, validities, resets, fault_list)


@st.composite
def params_and_scenarios(draw: st.DrawFn, n_cycles: int = 400) -> tuple[Params, Scenario]:
    """A parameter set and a scenario sized for it."""
    p = draw(params())
    return p, draw(scenarios(n_cycles=n_cycles, params=p))
