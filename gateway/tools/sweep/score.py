"""Many parameter sets stepped as the lanes of one bank over one log's inputs, and scored.

:func:`step_lanes` steps a :class:`gateway.voter.VoterBank` whose lanes are parameter
sets on the inputs a log gave the swept variable (:mod:`gateway.tools.sweep.capture`),
every lane the same inputs, and measures each lane as it goes. The definitions
(docs/sweep.md, "Scoring"):

* a **declaration** is a step at which a fault indication becomes active on a
  signal: persistent ``miscompare``, ``range``, ``flagged``, confirmed ``osc``; or
  on the variable, a confirmed ``split``. The power-on state has none, so an
  indication active at the first step is a declaration;
* a fault of the ground truth is **detected** at the first step, from its first
  cycle until ``window_s`` after its last, at which one of the indications of
  :data:`DETECTED_BY` for its kind is active on its signal (any signal for a fault
  of the variable); the **delay** is that step's cycle minus the fault's first;
* a **false alarm** is a declaration on a signal at a step that no scored fault of
  that signal, nor of the whole variable, explains: outside all their windows
  (from the first cycle to ``window_s`` after the last). A confirmed split is
  explained by any scored fault of the variable;
* **disturbances** (by default ``noise``) are neither faults to detect nor
  explanations of a declaration: a noisy sensor is a sensor, not a fault;
* the **error** is the largest ``|voted - truth|`` over the steps whose cycle the
  ground truth covers; the **deviation** the largest ``|voted - baseline's voted|``;
* times are whole steps, one period each: the time at each quality 0..4.

Every lane's figures depend on its own parameters and the inputs only (the bank's
lanes never mix), so a set scores the same in any block of any size: the sweep
on a cluster equals the sweep in one process, bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gateway.tools.sweep.capture import Inputs
from gateway.tools.sweep.truth import Fault, Truth
from gateway.voter import Params, VoterBank

#: per-signal fault indications of a VoterOutput that declare a fault
SIGNAL_KINDS = ("miscompare", "range", "flagged", "osc")
#: every declared kind, in the order of the result tables (``split`` = confirmed split)
DECLARED = (*SIGNAL_KINDS, "split")
#: what the detection may look at: the declared kinds and the instantaneous miscompare
INDICATIONS = (*DECLARED, "inst")

#: fault kind of the simulator -> the indications that detect it (docs/sweep.md)
DETECTED_BY: dict[str, tuple[str, ...]] = {
    # value faults: the persistent miscompare, or the range check when out of range
    "bias": ("miscompare", "range"),
    "drift": ("miscompare", "range"),
    "freeze": ("miscompare", "range"),
    "stuck": ("miscompare", "range"),
    "saturation": ("miscompare", "range"),
    # a spike is too short for the filter: its exclusion from the vote is the detection
    "spike": ("inst", "miscompare", "range"),
    # an oscillation: the oscillatory fault, or the miscompare below the band (2.3.4)
    "oscillation": ("osc", "miscompare", "range"),
    "noise": ("miscompare", "osc", "range"),
    # frames missing, flagged invalid or late: the flagged-fault window (timeouts feed it)
    "dropout": ("flagged",),
    "invalid": ("flagged",),
    "late": ("flagged",),
    # frames refused by their E2E check are input validity 0: the flagged-fault window
    "bad_crc": ("flagged",),
    "frozen_counter": ("flagged",),
    # the whole variable
    "split": ("split",),
}
#: kinds that are the sensors' nature rather than faults, by default
DISTURBANCES = ("noise",)
#: detection window after a fault's last cycle, by default (s)
WINDOW_S = 2.0
#: steps held between two measurements, at most (about 30 bytes per lane and step)
CHUNK = 128


def chunk_for(lanes: int) -> int:
    """Steps per measurement: the held indications of a chunk stay near 2 MB, in cache
    (docs/benchmarks.md, Sweep)."""
    return max(16, min(CHUNK, 2**16 // max(1, lanes)))


@dataclass(frozen=True)
class Scoring:
    """How faults are scored: the window after a fault, and the kinds not scored."""

    window_s: float = WINDOW_S
    disturbances: tuple[str, ...] = DISTURBANCES


@dataclass
class LaneMetrics:
    """One log, one block of lanes: what each lane did (arrays over lanes)."""

    steps: int
    period: float
    quality_steps: np.ndarray  # (5, P) int64: steps at quality 0..4
    declared: np.ndarray  # (len(DECLARED), P) int64
    max_deviation: np.ndarray  # (P,) from the baseline lane's voted value
    has_truth: bool = False
    max_error: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (P,) NaN: no truth
    false_alarms: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    faults: tuple[Fault, ...] = ()  # the scored faults
    delay_cycles: np.ndarray = field(  # (F, P): cycles from a fault's start to its detection, -1
        default_factory=lambda: np.zeros((0, 0), dtype=np.int32)
    )
    detect_kind: np.ndarray = field(  # (F, P): the INDICATIONS index that detected it, -1
        default_factory=lambda: np.zeros((0, 0), dtype=np.int8)
    )

    @property
    def lanes(self) -> int:
        return int(self.max_deviation.shape[0])

    def take(self, lanes: slice) -> LaneMetrics:
        """The metrics of some lanes (the baseline's reference lane dropped)."""
        return LaneMetrics(
            steps=self.steps,
            period=self.period,
            quality_steps=self.quality_steps[:, lanes].copy(),
            declared=self.declared[:, lanes].copy(),
            max_deviation=self.max_deviation[lanes].copy(),
            has_truth=self.has_truth,
            max_error=self.max_error[lanes].copy(),
            false_alarms=self.false_alarms[lanes].copy(),
            faults=self.faults,
            delay_cycles=self.delay_cycles[:, lanes].copy(),
            detect_kind=self.detect_kind[:, lanes].copy(),
        )


def scored_faults(truth: Truth, scoring: Scoring, cycles: np.ndarray) -> tuple[Fault, ...]:
    """The faults to detect: not disturbances, and starting before the last step voted."""
    if cycles.size == 0:
        return ()
    last = int(cycles[-1])
    return tuple(
        f
        for f in truth.faults
        if f.kind not in scoring.disturbances and f.first_cycle <= last and f.end_cycle > 0
    )


def step_lanes(
    inputs: Inputs,
    params: Sequence[Params],
    truth: Truth | None = None,
    scoring: Scoring = Scoring(),
    progress: Callable[[int], None] | None = None,
) -> LaneMetrics:
    """Step one bank, a lane per parameter set, on ``inputs`` and measure every lane.

    The last of ``params`` is the baseline: the deviation is taken from its voted
    value. ``progress(steps)`` is called after each chunk of steps.
    """
    lanes = len(params)
    bank = VoterBank(list(params))
    n = inputs.steps
    padded = -(-lanes // 8) * 8  # rows of whole 64-bit words: edges found 8 lanes at a time
    k_max = chunk_for(lanes)
    # the indications of K steps, row 0 the step before the chunk (power-on: none)
    bufs = {kind: np.zeros((k_max + 1, 4, padded), dtype=bool) for kind in (*SIGNAL_KINDS, "inst")}
    split = np.zeros((k_max + 1, padded), dtype=bool)
    words = {kind: b.reshape(k_max + 1, -1).view(np.uint64) for kind, b in bufs.items()}
    split_words = split.view(np.uint64)
    voted = np.zeros((k_max, lanes))
    quality = np.zeros((k_max, lanes), dtype=np.int8)

    quality_steps = np.zeros((5, lanes), dtype=np.int64)
    declared = np.zeros((len(DECLARED), lanes), dtype=np.int64)
    max_dev = np.zeros(lanes)
    base = lanes - 1

    if truth is not None:
        cycles = truth.cycles_of(inputs.slot, inputs.first_t, inputs.period)
        inside = (cycles >= 0) & (cycles < truth.cycles)
        true_value = np.full(n, np.nan)
        true_value[inside] = truth.truth[cycles[inside]]
        faults = scored_faults(truth, scoring, cycles)
        window = round(scoring.window_s / inputs.period)
        spans = [_rows(cycles, f.first_cycle, f.end_cycle + window) for f in faults]
        explained, explained_var = _explained(n, faults, spans)
        max_err = np.full(lanes, np.nan)
        false_alarms = np.zeros(lanes, dtype=np.int64)
        detect = np.full((len(faults), lanes), -1, dtype=np.int64)  # the cycle found
        detect_kind = np.full((len(faults), lanes), -1, dtype=np.int8)
    else:
        cycles = inputs.slot
        faults = ()
        spans = []

    # the instantaneous miscompare is kept only when a fault it detects is scored
    keep_inst = any("inst" in DETECTED_BY.get(f.kind, DECLARED) for f in faults)
    xs = np.broadcast_to(inputs.values[:, None, :], (n, lanes, 4))
    vs = np.broadcast_to(inputs.valid[:, None, :], (n, lanes, 4))
    rs = np.broadcast_to(inputs.reset[:, None], (n, lanes))
    mis, rng, flg, osc, inst = (bufs[k] for k in (*SIGNAL_KINDS, "inst"))
    step = bank.step
    power_on = set(inputs.power_on.tolist())  # rows after a gap: the bank from power-on
    fresh = VoterBank(list(params)).state if power_on else None
    for c0 in range(0, n, k_max):
        m = min(k_max, n - c0)
        for i in range(m):
            j = c0 + i
            if fresh is not None and j in power_on:
                bank.state = fresh
            out = step(xs[j], vs[j], rs[j])
            voted[i] = out.voted
            quality[i] = out.quality
            r = i + 1
            mis[r, :, :lanes] = out.miscompare.T
            rng[r, :, :lanes] = out.range.T
            flg[r, :, :lanes] = out.flagged.T
            osc[r, :, :lanes] = out.osc.T
            if keep_inst:
                inst[r, :, :lanes] = out.inst.T
            split[r, :lanes] = out.split_confirmed

        # time at each quality (a chunk all at 4, the common case, in one look)
        q = quality[:m]
        if int(q.min()) < 4:
            low = np.stack([np.count_nonzero(q == level, axis=0) for level in range(4)])
            quality_steps[:4] += low
            quality_steps[4] += m - low.sum(axis=0)
        else:
            quality_steps[4] += m
        v = voted[:m]
        np.maximum(max_dev, np.abs(v - v[:, base : base + 1]).max(axis=0), out=max_dev)

        # declarations: indications that rise, found a word (8 lanes) at a time
        rows = slice(c0, c0 + m)
        for d, kind in enumerate(DECLARED):
            w = split_words if kind == "split" else words[kind]
            rise = w[1 : m + 1] & ~w[:m]
            if not rise.any():
                continue
            if kind == "split":
                up = rise.view(bool)[:, :lanes]
                declared[d] += np.count_nonzero(up, axis=0)
                if truth is not None:
                    false_alarms += np.count_nonzero(up & ~explained_var[rows, None], axis=0)
            else:
                up4 = rise.view(bool).reshape(m, 4, padded)[:, :, :lanes]
                declared[d] += np.count_nonzero(up4, axis=(0, 1))
                if truth is not None:
                    false_alarms += np.count_nonzero(up4 & ~explained[rows, :, None], axis=(0, 1))

        if truth is not None:
            tv = true_value[rows]
            ok = np.isfinite(tv)
            if ok.any():
                err = np.abs(v[ok] - tv[ok, None]).max(axis=0)
                np.fmax(max_err, err, out=max_err)
            for fi, (f, (a, b)) in enumerate(zip(faults, spans, strict=True)):
                lo, hi = max(a, c0), min(b, c0 + m)
                if lo >= hi:
                    continue
                _detect(f, lo - c0, hi - c0, c0, cycles, bufs, split, lanes, detect[fi],
                        detect_kind[fi])  # fmt: skip
        for kind in bufs:
            bufs[kind][0] = bufs[kind][m]
        split[0] = split[m]
        if progress is not None:
            progress(m)

    metrics = LaneMetrics(
        steps=n,
        period=inputs.period,
        quality_steps=quality_steps,
        declared=declared,
        max_deviation=max_dev,
    )
    if truth is not None:
        metrics.has_truth = True
        metrics.max_error = max_err
        metrics.false_alarms = false_alarms
        metrics.faults = faults
        first = np.array([f.first_cycle for f in faults], dtype=np.int64).reshape(-1, 1)
        metrics.delay_cycles = np.where(detect >= 0, detect - first, -1).astype(np.int32)
        metrics.detect_kind = detect_kind
    else:
        metrics.max_error = np.full(lanes, np.nan)
        metrics.false_alarms = np.zeros(lanes, dtype=np.int64)
    return metrics


def _rows(cycles: np.ndarray, first: int, end: int) -> tuple[int, int]:
    """The steps whose cycle is in [first, end) (cycles increase by one per step)."""
    a = int(np.searchsorted(cycles, first, side="left"))
    b = int(np.searchsorted(cycles, end, side="left"))
    return a, b


def _explained(
    n: int, faults: Sequence[Fault], spans: Sequence[tuple[int, int]]
) -> tuple[np.ndarray, np.ndarray]:
    """Per step, the signals (n, 4) and the variable (n,) whose declarations a fault
    explains."""
    signals = np.zeros((n, 4), dtype=bool)
    variable = np.zeros(n, dtype=bool)
    for f, (a, b) in zip(faults, spans, strict=True):
        if f.signal is None:
            signals[a:b] = True
        else:
            signals[a:b, f.signal - 1] = True
        variable[a:b] = True
    return signals, variable


def _detect(
    fault: Fault,
    lo: int,
    hi: int,
    c0: int,
    cycles: np.ndarray,
    bufs: dict[str, np.ndarray],
    split: np.ndarray,
    lanes: int,
    detect: np.ndarray,
    detect_kind: np.ndarray,
) -> None:
    """Fill in the lanes that detect ``fault`` within rows [lo, hi) of this chunk."""
    open_ = detect < 0
    if not open_.any():
        return
    kinds = DETECTED_BY.get(fault.kind, DECLARED)
    best = np.full(lanes, np.iinfo(np.int64).max)
    best_kind = np.full(lanes, -1, dtype=np.int8)
    for kind in kinds:
        active: np.ndarray
        if kind == "split":
            active = split[1 + lo : 1 + hi, :lanes]
        elif fault.signal is None:
            active = np.logical_or.reduce(bufs[kind][1 + lo : 1 + hi, :, :lanes], axis=1)
        else:
            active = bufs[kind][1 + lo : 1 + hi, fault.signal - 1, :lanes]
        hit = active.any(axis=0)
        if not hit.any():
            continue
        first = active.argmax(axis=0)
        better = hit & (first < best)
        best = np.where(better, first, best)
        best_kind = np.where(better, np.int8(INDICATIONS.index(kind)), best_kind)
    found = open_ & (best_kind >= 0)
    if found.any():
        detect[found] = cycles[c0 + lo + best[found]]
        detect_kind[found] = best_kind[found]


__all__ = [
    "CHUNK",
    "DECLARED",
    "DETECTED_BY",
    "DISTURBANCES",
    "INDICATIONS",
    "SIGNAL_KINDS",
    "WINDOW_S",
    "LaneMetrics",
    "Scoring",
    "chunk_for",
    "scored_faults",
    "step_lanes",
]
