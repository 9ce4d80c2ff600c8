"""The voter bank: B independent four-signal voters stepped together with numpy.

A lane is one voter (paper section 2): the gateway gives each voted variable a
lane, a parameter sweep gives each parameter set a lane. Lanes may have
different parameters. One :meth:`VoterBank.step` runs every module of the
paper once, in the order of docs/voter.md, so that each cycle's outputs are
consistent with that cycle's inputs:

    flagged (2.3.1) -> range (2.3.3) -> oscillation detector (2.3.4)
    -> split (2.3.5) -> persistent miscompare (2.3.2) -> oscillatory faults
    (2.3.4) -> consolidation (2.4) -> instantaneous miscompare (2.3.2)
    -> vote (2.5) -> fading (2.6)

Before them, a lane whose every input validity has been 0 for longer than the
re-acquisition time starts again as at power-on in the first cycle with a valid
signal (R-D-21, not in the paper).

No I/O, no clock: the caller supplies one sample per signal per cycle.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from gateway.voter import (
    consolidation,
    fading,
    flagged,
    inputs,
    miscompare,
    oscillation,
    split,
)
from gateway.voter import range as range_check
from gateway.voter.arrays import PerLane
from gateway.voter.params import Params
from gateway.voter.vote import vote
from gateway.voter.window import SlidingCount


@dataclass(frozen=True)
class VoterOutput:
    """One cycle's outputs, lane axis first; the names are the output CSV's columns."""

    voted: np.ndarray  # (B,) float: the voted value z(k)
    faded: np.ndarray  # (B,) float: the faded voted value w(k), Eq. (1)
    quality: np.ndarray  # (B,) int: number of signals used, 0..4
    valid: np.ndarray  # (B, 4) consolidated validity
    inst: np.ndarray  # (B, 4) instantaneous miscompare (out of this vote)
    miscompare: np.ndarray  # (B, 4) persistent miscompare fault
    range: np.ndarray  # (B, 4) declared out-of-range fault
    flagged: np.ndarray  # (B, 4) flagged fault
    osc_possible: np.ndarray  # (B, 4) possible oscillatory fault
    osc: np.ndarray  # (B, 4) confirmed oscillatory fault
    split_suspected: np.ndarray  # (B,)
    split_confirmed: np.ndarray  # (B,)
    reacquired: np.ndarray  # (B,) this cycle started as at power-on after an outage (R-D-21)
    used: np.ndarray  # (B, 4) signals in this cycle's vote


@dataclass
class BankState:
    """A snapshot of every lane's voter state (copies; windows in time order).

    It can be restored into a bank with the same number of lanes, also one
    with other parameters (a config reload): windows are re-counted with the
    new lengths.
    """

    flag_history: np.ndarray  # (B, 4, L) bool, oldest first
    osc_history: np.ndarray  # (B, 4, L) bool, oldest first
    sample: np.ndarray  # (B, 4) held value, NaN: none yet
    range_count: np.ndarray
    range_fault: np.ndarray
    bp_z1: np.ndarray
    bp_z2: np.ndarray
    side: np.ndarray
    split_count: np.ndarray  # (B,)
    split_confirmed: np.ndarray  # (B,)
    filt: np.ndarray
    own: np.ndarray
    pair: np.ndarray
    partner: np.ndarray
    osc_count: np.ndarray
    osc_possible: np.ndarray
    osc_confirmed: np.ndarray
    latched: np.ndarray
    fault_count: np.ndarray
    heal_count: np.ndarray
    vote_value: np.ndarray
    voted: np.ndarray  # (B,)
    primed: np.ndarray  # (B,)
    used: np.ndarray
    faded: np.ndarray  # (B,)
    fade_start: np.ndarray  # (B,)
    fade_elapsed: np.ndarray  # (B,)
    fade_active: np.ndarray  # (B,)
    outage: np.ndarray  # (B,) cycles in a row with every input validity 0 (R-D-21)

    @property
    def lanes(self) -> int:
        return int(self.voted.shape[0])

    def take(self, indices: Sequence[int]) -> BankState:
        """The state of some lanes, in the order given."""
        idx = np.asarray(indices, dtype=np.int64)
        return BankState(**{f.name: getattr(self, f.name)[idx].copy() for f in fields(self)})

    @staticmethod
    def join(states: Sequence[BankState]) -> BankState:
        """Lanes of several snapshots one after the other (windows padded to one length)."""
        if not states:
            raise ValueError("BankState.join needs at least one state")
        out = {}
        for f in fields(BankState):
            parts = [getattr(s, f.name) for s in states]
            if f.name.endswith("_history"):
                length = max(p.shape[2] for p in parts)
                parts = [_pad_history(p, length, f.name == "flag_history") for p in parts]
            out[f.name] = np.concatenate(parts, axis=0)
        return BankState(**out)


def _pad_history(history: np.ndarray, length: int, fill: bool) -> np.ndarray:
    missing = length - history.shape[2]
    if missing <= 0:
        return history
    pad = np.full((*history.shape[:2], missing), fill, dtype=bool)
    return np.concatenate([pad, history], axis=2)


#: an outage count no lane reaches: re-acquisition switched off
_NEVER = int(np.iinfo(np.int64).max)


def _param(values: Sequence[float], dtype: type[float] | type[int] | type[bool]) -> PerLane:
    """A parameter as a (B,) array (broadcasts over (4, B)), or a scalar when shared."""
    first = values[0]
    if all(v == first for v in values):
        return dtype(first)
    arr: np.ndarray = np.asarray(values, dtype=dtype)
    return arr


class _Coefficients:
    """The lanes' parameters as arrays (or scalars when shared), built once."""

    def __init__(self, params: tuple[Params, ...]) -> None:
        d = [p.derived for p in params]
        self.window = np.array([p.flagged.window_cycles for p in params])
        self.min_valid = _param([p.flagged.min_valid_cycles for p in params], int)
        self.lower = _param([p.range.lower for p in params], float)
        self.upper = _param([p.range.upper for p in params], float)
        self.range_cycles = _param([x.range_cycles for x in d], int)
        self.instant = _param([p.miscompare.instant_threshold for p in params], float)
        self.on = _param([p.miscompare.persistent_on for p in params], float)
        self.off = _param([p.miscompare.persistent_off for p in params], float)
        self.gain = _param([x.miscompare_gain for x in d], float)
        self.b0 = _param([x.bp_b0 for x in d], float)
        self.b2 = _param([x.bp_b2 for x in d], float)
        self.a1 = _param([x.bp_a1 for x in d], float)
        self.a2 = _param([x.bp_a2 for x in d], float)
        self.amplitude = _param([p.oscillation.amplitude_threshold for p in params], float)
        self.neg_amplitude = -self.amplitude
        self.osc_window = np.array([x.osc_window_cycles for x in d])
        self.half_cycles = _param([x.osc_half_cycles for x in d], int)
        self.confirm_cycles = _param([x.osc_confirm_cycles for x in d], int)
        self.large_half = _param([p.split.large_threshold / 2 for p in params], float)
        self.small = _param([p.split.small_threshold for p in params], float)
        self.split_cycles = _param([x.split_cycles for x in d], int)
        self.healing = _param([x.healing_cycles for x in d], int)
        self.cons_cycles = _param([x.consolidation_cycles for x in d], int)
        # R-D-21: an outage longer than this restarts the lane; never where switched off
        self.reacq_cycles = _param(
            [
                x.reacquisition_cycles if p.reacquisition.enabled else _NEVER
                for p, x in zip(params, d, strict=True)
            ],
            int,
        )
        steps = [x.fade_step for x in d]
        self.fade_enabled = _param([bool(np.isfinite(s)) for s in steps], bool)
        self.fade_step = _param([s if np.isfinite(s) else 0.0 for s in steps], float)


def lane_bytes(p: Params) -> int:
    """A lane's memory, about: its per-signal state, its two windows' rings, one step's
    temporaries, its coefficients and its entry in the parameter tuple (bytes)."""
    rings = 4 * (p.flagged.window_cycles + p.derived.osc_window_cycles)
    return 8 * 4 * 24 + rings + 8 * 4 * 64 + 8 * 33


#: banks needing more than this are first asked of the kernel (bytes)
_PROBE_BYTES = 1 << 26


def _check_memory(lanes: int, p: Params) -> None:
    """Refuse at once a bank larger than this machine can hold: building it would end
    in the kernel's OOM killer, not in an error. The kernel is asked for the whole
    amount as one untouched reservation, which it refuses when it cannot give it."""
    if not isinstance(lanes, int):
        return  # the lane count's own checks below say what is wrong with it
    need = lanes * lane_bytes(p)
    if need <= _PROBE_BYTES:
        return
    try:
        probe = np.empty(need, dtype=np.uint8)  # reserved, never written: costs nothing
    except MemoryError:
        raise MemoryError(
            f"VoterBank: {lanes:,} lanes need about {need / 2**30:,.1f} GiB, more than this "
            "machine can give"
        ) from None
    del probe


_F64 = np.dtype(np.float64)
_BOOL = np.dtype(np.bool_)

#: state fields kept (4, B) inside the bank and (B, 4) in a BankState
_SIGNAL_FIELDS = (
    "sample",
    "range_count",
    "range_fault",
    "side",
    "filt",
    "own",
    "pair",
    "partner",
    "osc_count",
    "osc_possible",
    "osc_confirmed",
    "latched",
    "fault_count",
    "heal_count",
    "vote_value",
    "used",
)
#: state fields that are (B,) in both
_LANE_FIELDS = (
    "split_count",
    "split_confirmed",
    "voted",
    "primed",
    "faded",
    "fade_start",
    "fade_elapsed",
    "fade_active",
    "outage",
)


class VoterBank:
    """B four-signal voters (lanes), stepped together.

    ``VoterBank(params)`` with one :class:`Params` and ``lanes`` copies of it, or
    a sequence of Params (one per lane). ``step`` takes (B, 4) values, (B, 4)
    input validities and a (B,) Reset; ``state`` is a snapshot that can be
    saved and restored. Inside, arrays are signal-major (4, B): reductions over
    the four signals are then row operations, fast for many lanes.
    """

    def __init__(self, params: Params | Sequence[Params], lanes: int | None = None) -> None:
        if isinstance(params, Params):
            n = 1 if lanes is None else lanes
            _check_memory(n, params)
            plist = (params,) * n
        else:
            plist = tuple(params)
            if lanes is not None and lanes != len(plist):
                raise ValueError(f"lanes={lanes} but {len(plist)} parameter sets were given")
        if not plist:
            raise ValueError("a voter bank needs at least one lane")
        for p in plist:
            if not isinstance(p, Params):
                raise TypeError(f"expected Params, got {type(p).__name__}")
        self._params = plist
        self._shape = (len(plist), 4)
        self._rshape = (len(plist),)
        self._c = _Coefficients(plist)
        self._reset_state()
        #: the power-on state, which a re-acquisition restores lane by lane (R-D-21)
        self._power_on = self.state

    # -- construction ---------------------------------------------------------
    def _reset_state(self) -> None:
        b, c = len(self._params), self._c
        z4 = np.zeros((4, b), dtype=np.int64)
        f4 = np.zeros((4, b), dtype=bool)
        f4.flags.writeable = False  # shared by several fields and outputs: never mutated
        self._none = f4
        self._flag_win = SlidingCount(b, c.window, fill=True)
        self._osc_win = SlidingCount(b, c.osc_window, fill=False)
        self._bp = oscillation.BandPass(b, c.b0, c.b2, c.a1, c.a2)
        self._sample = np.full((4, b), np.nan)
        self._range_count, self._range_fault = z4, f4
        self._side = np.zeros((4, b), dtype=np.int8)
        self._split_count = np.zeros(b, dtype=np.int64)
        self._split_confirmed = np.zeros(b, dtype=bool)
        self._filt = np.zeros((4, b))
        self._own, self._pair = f4, f4
        self._partner = np.zeros((4, b), dtype=np.int8)
        self._osc_count, self._osc_possible, self._osc_confirmed = z4, f4, f4
        self._latched, self._fault_count, self._heal_count = f4, z4, z4
        self._vote_value = np.full((4, b), np.nan)
        self._voted = np.zeros(b)
        self._primed = np.zeros(b, dtype=bool)
        self._used = f4
        self._faded = np.zeros(b)
        self._fade_start = np.zeros(b)
        self._fade_elapsed = np.zeros(b, dtype=np.int64)
        self._fade_active = np.zeros(b, dtype=bool)
        self._outage = np.zeros(b, dtype=np.int64)
        self._sync_flags()

    def _sync_flags(self) -> None:
        """Python-level summaries that let a quiet cycle skip whole modules."""
        self._all_primed = np.count_nonzero(self._primed) == self._primed.size
        self._no_value_prev = np.isnan(self._sample)
        self._all_have = not bool(np.count_nonzero(self._no_value_prev))
        self._range_busy = bool(
            np.count_nonzero(self._range_count) or np.count_nonzero(self._range_fault)
        )
        self._split_busy = bool(
            np.count_nonzero(self._split_count) or np.count_nonzero(self._split_confirmed)
        )
        self._osc_busy = bool(
            self._osc_possible.any() or self._osc_confirmed.any() or self._osc_count.any()
        )
        self._pair_busy = bool(np.count_nonzero(self._pair))
        self._cons_busy = bool(
            np.count_nonzero(self._latched) or np.count_nonzero(self._fault_count)
        )
        self._fade_busy = bool(np.count_nonzero(self._fade_active))
        self._outage_busy = bool(np.count_nonzero(self._outage))

    @property
    def lanes(self) -> int:
        return len(self._params)

    @property
    def params(self) -> tuple[Params, ...]:
        return self._params

    # -- state ----------------------------------------------------------------
    @property
    def state(self) -> BankState:
        """A snapshot (copies, lane-first) of every lane's state."""
        fields_ = {name: getattr(self, "_" + name).T.copy() for name in _SIGNAL_FIELDS}
        fields_.update({name: getattr(self, "_" + name).copy() for name in _LANE_FIELDS})
        return BankState(
            flag_history=self._flag_win.history(),
            osc_history=self._osc_win.history(),
            bp_z1=self._bp.z1.T.copy(),
            bp_z2=self._bp.z2.T.copy(),
            **fields_,
        )

    @state.setter
    def state(self, snapshot: BankState) -> None:
        if snapshot.lanes != self.lanes:
            raise ValueError(f"state has {snapshot.lanes} lanes but the bank has {self.lanes}")
        for name in _SIGNAL_FIELDS:
            setattr(self, "_" + name, np.ascontiguousarray(getattr(snapshot, name).T))
        for name in _LANE_FIELDS:
            setattr(self, "_" + name, getattr(snapshot, name).copy())
        self._flag_win.restore(snapshot.flag_history)
        self._osc_win.restore(snapshot.osc_history)
        self._bp.z1 = np.ascontiguousarray(snapshot.bp_z1.T)
        self._bp.z2 = np.ascontiguousarray(snapshot.bp_z2.T)
        self._sync_flags()

    def _restart(self, lanes: np.ndarray) -> None:
        """R-D-21: the ``lanes`` ((B,) bool) start again as at power-on, the others go on.

        Through the snapshot, whose restore R-D-19 makes exact: the restarted lanes hold
        what a new bank holds, field by field. Only in a cycle that re-acquires.
        """
        now, fresh = self.state, self._power_on
        merged = {}
        for f in fields(BankState):
            a = getattr(now, f.name)
            mask = lanes.reshape(-1, *([1] * (a.ndim - 1)))
            merged[f.name] = np.where(mask, getattr(fresh, f.name), a)
        self.state = BankState(**merged)

    # -- the cycle --------------------------------------------------------------
    def _checked(
        self, values: ArrayLike, validities: ArrayLike, reset: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The slow path of :meth:`step`: check and convert (gateway.voter.inputs)."""
        b = self.lanes
        one = b == 1
        shapes = [(b, 4), (4,)] if one else [(b, 4)]
        meaning = ["lanes x signals", "signals"][: len(shapes)]
        want = inputs.expected_text(shapes, meaning)
        x = inputs.values(values, shapes, want)
        v = inputs.flags(validities, shapes, want, "validities")
        rshapes = [(b,), ()] if one else [(b,)]
        want = inputs.expected_text(rshapes, ["lanes", "one lane"][: len(rshapes)])
        r = inputs.flags(reset, rshapes, want, "reset")
        return x, v, r

    def run(self, values: ArrayLike, validities: ArrayLike, reset: ArrayLike) -> list[VoterOutput]:
        """Step once per cycle of a recorded run: (n, B, 4), (n, B, 4), (n, B).

        For a one-lane bank (n, 4), (n, 4) and (n,) are accepted too. The
        inputs are checked as :meth:`step` checks them, once for the whole run.
        """
        b = self.lanes
        shapes: list[tuple[int | str, ...]] = [("n", b, 4)] + ([("n", 4)] if b == 1 else [])
        meaning = ["cycles x lanes x signals", "cycles x signals"][: len(shapes)]
        want = inputs.expected_text(shapes, meaning)
        x = inputs.values(values, [(-1, b, 4), (-1, 4)][: len(shapes)], want)
        n = x.shape[0]
        shaped = [(n, b, 4), (n, 4)][: len(shapes)]
        want = inputs.expected_text([(n, *s[1:]) for s in shapes], meaning)
        v = inputs.flags(validities, shaped, want, "validities")
        rshapes: list[tuple[int | str, ...]] = [(n, b)] + ([(n,)] if b == 1 else [])
        want = inputs.expected_text(rshapes, ["cycles x lanes", "cycles"][: len(rshapes)])
        r = inputs.flags(reset, [(n, b), (n,)][: len(rshapes)], want, "reset")
        return [self.step(x[k], v[k], r[k]) for k in range(n)]

    def step(self, values: ArrayLike, validities: ArrayLike, reset: ArrayLike) -> VoterOutput:
        """One execution cycle of every lane (docs/voter.md, steps 1 to 10).

        ``values`` (B, 4) real numbers (NaN or inf: that sample is invalid),
        ``validities`` (B, 4) and ``reset`` (B,) booleans or 0/1; a one-lane bank
        also takes (4,), (4,) and a scalar. Anything else is a ``ValueError``
        naming the expected shape or the bad value. float64 and bool arrays of
        exactly these shapes take a fast path with no conversion.

        Modules whose state is quiet and whose trigger is absent are skipped;
        the result is the same as running them (the oracle comparison checks it).
        """
        shape = self._shape
        if not (
            type(values) is np.ndarray
            and type(validities) is np.ndarray
            and type(reset) is np.ndarray
            and values.dtype is _F64
            and validities.dtype is _BOOL
            and reset.dtype is _BOOL
            and values.shape == shape
            and validities.shape == shape
            and reset.shape == self._rshape
        ):
            values, validities, reset = self._checked(values, validities, reset)
        c = self._c
        none = self._none
        x = np.ascontiguousarray(values.T)
        iv = np.ascontiguousarray(validities.T)
        rst = reset
        r = rst if np.count_nonzero(rst) else None

        # 0. re-acquisition (R-D-21): every input validity 0 for longer than the
        # re-acquisition time, and a valid signal now: this lane starts as at power-on
        ivf = flagged.input_validity(x, iv)
        reacquired = none[0]
        if self._outage_busy or np.count_nonzero(ivf) != ivf.size:
            any_valid = np.logical_or.reduce(ivf, axis=0)
            if self._outage_busy or np.count_nonzero(any_valid) != any_valid.size:
                restart = flagged.reacquire(any_valid, self._outage, c.reacq_cycles)
                if np.count_nonzero(restart):
                    self._restart(restart)
                    reacquired = restart
                self._outage = flagged.outage(any_valid, self._outage)
                self._outage_busy = bool(np.count_nonzero(self._outage))

        # 1-2. flagged window, range check and the value hold (2.3.1, 2.3.3)
        count = flagged.update_window(self._flag_win, ivf)
        oor = range_check.out_of_range(x, ivf, c.lower, c.upper)
        oor_any = bool(np.count_nonzero(oor))
        accept = ivf & ~oor if oor_any else ivf
        sample = range_check.hold(x, accept, self._sample)
        self._sample = sample
        if oor_any or self._range_busy or r is not None:
            self._range_count, self._range_fault = range_check.persistence(
                oor, accept, self._range_count, self._range_fault, c.range_cycles, r
            )
            self._range_busy = bool(
                np.count_nonzero(self._range_count) or np.count_nonzero(self._range_fault)
            )
        rng = self._range_fault
        if self._all_have:
            no_value, has, first = none, None, None
        else:
            no_value = np.isnan(sample)
            has = ~no_value
            first = has & self._no_value_prev  # the first accepted sample primes the filter
            self._all_have = not bool(np.count_nonzero(no_value))
        flg = flagged.indicate(count, c.min_valid, no_value)
        self._no_value_prev = no_value

        # 3. oscillation detector (2.3.4 parts 1 and 2)
        y = self._bp.run(sample, has, first)
        osc_count, self._side = oscillation.count_half_cycles(
            y, self._side, c.amplitude, c.neg_amplitude, self._osc_win, none
        )
        oscillating = osc_count >= c.half_cycles

        # 4. 2-by-2 split scenario (2.3.5): the four signals valid as the cycle starts
        # (a Reset restores every validity first), no flagged or range fault, and the
        # two pairs apart; it retains the miscompare filters at once (2.3.2)
        valid_prev = ~self._latched
        valid_entry = valid_prev if r is None else valid_prev | r
        bad = flg | rng
        basis = valid_entry & ~bad
        all4 = np.logical_and.reduce(basis, axis=0)
        # cond. 2 needs the middle two >= large apart: a quiet lane skips the module
        maybe = all4 & (
            np.maximum.reduce(sample, axis=0) - np.minimum.reduce(sample, axis=0) >= c.large_half
        )
        split_on = self._split_busy or bool(np.count_nonzero(maybe))
        if split_on:
            conf_prev = self._split_confirmed if r is None else self._split_confirmed & ~r
            scenario = split.scenario(sample, maybe, c.large_half, c.small)
            retain = scenario | conf_prev
            any_retain = bool(np.count_nonzero(retain))
        else:
            conf_prev = scenario = retain = none[0]
            any_retain = False

        # 5. persistent miscompare, against the previous voted value (2.3.2)
        error = np.abs(sample - self._voted)
        bad_any = bool(np.count_nonzero(bad))
        if bad_any or any_retain or not self._all_primed:
            hold = bad | retain | ~self._primed
        else:
            hold = None
        self._filt, own = miscompare.persistent(
            error, hold, self._filt, self._own, c.gain, c.on, c.off, r
        )
        self._own = own
        if self._pair_busy or np.count_nonzero(own):
            self._pair, self._partner = miscompare.two_valid_rule(
                own, valid_prev, self._pair, self._partner, r
            )
            self._pair_busy = bool(np.count_nonzero(self._pair))
            mis = own | self._pair
        else:
            mis = own

        # 6. oscillatory faults (2.3.4 part 3)
        if self._osc_busy or np.count_nonzero(oscillating):
            ob = basis & ~mis & ~conf_prev
            osc_poss, osc_conf, self._osc_count = oscillation.faults(
                oscillating, ob, self._osc_count, self._osc_confirmed, c.confirm_cycles, r
            )
            self._osc_possible, self._osc_confirmed = osc_poss, osc_conf
            self._osc_busy = bool(
                np.count_nonzero(osc_poss)
                or np.count_nonzero(osc_conf)
                or np.count_nonzero(self._osc_count)
            )
            osc_any = True
        else:
            osc_poss = osc_conf = none
            osc_any = False

        # 6b. split suspicion and confirmation (2.3.5): the scenario on four signals
        # that have no oscillatory or persistent miscompare fault in this very cycle
        if split_on:
            healthy = ~(mis | osc_conf) if osc_any else ~mis
            cond = scenario & np.logical_and.reduce(healthy, axis=0)
            split_susp, split_conf, self._split_count = split.persistence(
                cond, self._split_count, conf_prev, c.split_cycles, r
            )
            self._split_confirmed = split_conf
            self._split_busy = bool(
                np.count_nonzero(split_conf) or np.count_nonzero(self._split_count)
            )
            split_any = split_susp | split_conf
            any_split = bool(np.count_nonzero(split_any))
        else:
            split_susp = split_conf = split_any = none[0]
            any_split = False

        # 7. validity consolidation (2.4)
        fault = bad | mis
        if osc_any:
            fault = fault | osc_conf
        if any_split:
            fault = fault | split_conf
        if self._cons_busy or r is not None or np.count_nonzero(fault):
            self._latched, self._fault_count, self._heal_count = consolidation.consolidate(
                fault, self._latched, self._fault_count, self._heal_count,
                c.cons_cycles, c.healing, r,
            )  # fmt: skip
            self._cons_busy = bool(
                np.count_nonzero(self._latched) or np.count_nonzero(self._fault_count)
            )
        valid = ~self._latched

        # 8. instantaneous miscompare, on this cycle's valid set (2.3.2)
        candidates = valid
        if bad_any:
            candidates = candidates & ~bad
        if osc_any:
            # a possible oscillatory fault is no fault yet (2.3.4): still a valid signal
            candidates = candidates & ~osc_conf
        if any_split:
            candidates = candidates & ~split_any
        enabled = self._primed if r is None else self._primed & ~r
        inst = miscompare.instantaneous(error, candidates, enabled, c.instant)

        # 9. voted value and quality (2.5)
        vote_value = np.where(osc_poss, self._vote_value, sample) if osc_any else sample
        self._vote_value = vote_value
        used = valid & ~inst
        if any_split:
            used = used & ~split_any
        if not self._all_have or osc_any:
            used = used & ~np.isnan(vote_value)
        voted, quality = vote(vote_value, used, self._voted)
        if self._all_primed:
            first_vote = None
        else:
            first_vote = ~self._primed & (quality > 0)
            self._primed = self._primed | first_vote
            self._all_primed = np.count_nonzero(self._primed) == self._primed.size
        self._voted = voted

        # 10. fading (2.6)
        change = np.logical_or.reduce(used != self._used, axis=0)
        self._used = used
        if self._fade_busy or np.count_nonzero(change):
            bypass = first_vote if first_vote is not None else none[0]
            if r is not None:
                bypass = bypass | r
            self._faded, self._fade_start, self._fade_elapsed, self._fade_active = fading.fade(
                voted, change, bypass, self._faded, self._fade_start,
                self._fade_elapsed, self._fade_active, c.fade_step, c.fade_enabled,
            )  # fmt: skip
            self._fade_busy = bool(np.count_nonzero(self._fade_active))
        else:
            self._faded = voted

        return VoterOutput(
            voted=voted,
            faded=self._faded,
            quality=quality.astype(np.int64),
            valid=valid.T,
            inst=inst.T,
            miscompare=mis.T,
            range=rng.T,
            flagged=flg.T,
            osc_possible=osc_poss.T,
            osc=osc_conf.T,
            split_suspected=split_susp,
            split_confirmed=split_conf,
            reacquired=reacquired,
            used=used.T,
        )


__all__ = ["BankState", "VoterBank", "VoterOutput"]
