"""The voter bank itself: construction errors, run's shape errors, the power-on
snapshot, and restoring a snapshot in the middle of every kind of fault.

Mutation testing (bench/mutation.py) showed these untested: the exact text of
the bank's one-line errors, the types and values of a power-on snapshot, and
the bank's shortcut flags, which a restore recomputes (R-D-19). Each test names
its requirement; parameters are the paper's unless a test says otherwise.
"""

from __future__ import annotations

import warnings
from dataclasses import fields

import numpy as np
import pytest
from kit.voter import assert_same_fields, params, tile_lanes

from gateway.voter import BankState, Params, VoterBank, VoterOutput

req = pytest.mark.req
SPREAD = (2.9, 3.0, 3.2, 3.4)


# -- construction and run(): one-line errors naming what is wrong (R-D-18) --------------


@req("R-D-18", "R-D-20")
def test_bank_construction_errors_name_what_is_wrong():
    """A bank of lanes needs one Params per lane: each wrong call says exactly why."""
    p = params()
    cases = [
        (([p, p],), {"lanes": 3}, ValueError, "lanes=3 but 2 parameter sets were given"),
        (([],), {}, ValueError, "a voter bank needs at least one lane"),
        (((),), {"lanes": 0}, ValueError, "a voter bank needs at least one lane"),
        (([p, 1],), {}, TypeError, "expected Params, got int"),
        (([p, "paper.yaml"],), {}, TypeError, "expected Params, got str"),
    ]
    for args, kwargs, error, message in cases:
        with pytest.raises(error) as info:
            VoterBank(*args, **kwargs)
        assert str(info.value) == message, (args, kwargs)
    assert VoterBank(p, lanes=3).lanes == 3 and VoterBank([p, p], lanes=2).lanes == 2


def _run_error(bank: VoterBank, x, v, r) -> str:
    with pytest.raises(ValueError) as info:
        bank.run(x, v, r)
    return str(info.value)


@req("R-D-18")
def test_run_shape_errors_state_every_accepted_shape_and_its_meaning():
    """run() names the shapes it takes, with their meaning; a one-lane bank also takes
    the lane axis left out (and only it): the reset of a two-lane bank must be (n, 2)."""
    n = 5
    one = VoterBank(params())
    x1, v1, r1 = np.ones((n, 1, 4)), np.ones((n, 1, 4), bool), np.zeros((n, 1), bool)
    assert _run_error(one, np.ones((n, 3)), v1, r1) == (
        "values must have shape (n, 1, 4) (cycles x lanes x signals) "
        "or (n, 4) (cycles x signals), got (5, 3)"
    )
    assert _run_error(one, x1, np.ones((n, 3), bool), r1) == (
        "validities must have shape (5, 1, 4) (cycles x lanes x signals) "
        "or (5, 4) (cycles x signals), got (5, 3)"
    )
    assert _run_error(one, x1, v1, np.zeros((n, 3), bool)) == (
        "reset must have shape (5, 1) (cycles x lanes) or (5,) (cycles), got (5, 3)"
    )
    # the documented short forms are accepted by a one-lane bank
    assert len(one.run(np.ones((n, 4)), np.ones((n, 4), bool), np.zeros(n, bool))) == n

    two = VoterBank(params(), lanes=2)
    x2, v2, r2 = np.ones((n, 2, 4)), np.ones((n, 2, 4), bool), np.zeros((n, 2), bool)
    assert _run_error(two, np.ones((n, 4)), v2, r2) == (
        "values must have shape (n, 2, 4) (cycles x lanes x signals), got (5, 4)"
    )
    assert _run_error(two, x2, np.ones((n, 4), bool), r2) == (
        "validities must have shape (5, 2, 4) (cycles x lanes x signals), got (5, 4)"
    )
    for bad in (np.zeros(n, bool), np.zeros((n, 3), bool)):
        assert _run_error(two, x2, v2, bad) == (
            f"reset must have shape (5, 2) (cycles x lanes), got {bad.shape}"
        )
    assert len(two.run(x2, v2, r2)) == n


# -- the power-on snapshot (R-D-10, R-D-19) ----------------------------------------------

#: BankState fields by what they hold: whole numbers of cycles (R-D-9) or signal
#: numbers and sides, indications and flags, and real values
_COUNTS = ("range_count", "split_count", "osc_count", "fault_count", "heal_count",
           "fade_elapsed", "side", "partner", "outage")  # fmt: skip
_FLAGS = ("flag_history", "osc_history", "range_fault", "split_confirmed", "own", "pair",
          "osc_possible", "osc_confirmed", "latched", "primed", "used", "fade_active")  # fmt: skip
_VALUES = ("sample", "bp_z1", "bp_z2", "filt", "vote_value", "voted", "faded", "fade_start")


def _kinds(state: BankState) -> dict[str, str]:
    return {f.name: getattr(state, f.name).dtype.kind for f in fields(state)}


def _busy_run(bank: VoterBank, n: int = 400) -> None:
    """Every module active at least once (with the FAST parameters below and a filter
    time constant of 0.2 s): flagged, range, oscillation, miscompare, a confirmed
    2-by-2 split, Reset, fading."""
    k = np.arange(n)
    x = np.tile(np.array(SPREAD), (n, 1))
    v = np.ones((n, 4), bool)
    v[10:14, 2] = False  # flagged
    x[40:70, 0] = 12.0  # out of range, declared after 5 cycles
    x[80:130, 1] += 1.5 * np.sin(2 * np.pi * 3.0 * k[80:130] / 100.0)  # oscillates
    x[230:270, 2:] = (6.1, 6.15)  # two pairs apart: suspected, then confirmed
    r = np.zeros(n, bool)
    r[290] = True  # clears the split
    x[320:360, 3] = 7.0  # persistent miscompare
    bank.run(*tile_lanes(x, v, r, bank.lanes))


@req("R-D-10", "R-D-19", "R-D-9")
def test_power_on_snapshot_is_the_documented_initial_state():
    """Power-on is as after a Reset (R-D-10), and its snapshot says so field by field with
    the types every later snapshot has: counters are whole numbers of cycles (R-D-9),
    indications booleans, values real; no value is held and none has been voted."""
    for lanes in (1, 3):
        p = params(**FAST, miscompare__filter_tau_s=0.2)
        s = VoterBank(p, lanes=lanes).state
        assert s.lanes == lanes
        four = (lanes, 4)
        assert s.flag_history.shape == (lanes, 4, p.flagged.window_cycles)
        assert s.flag_history.all()  # every window full of ones
        assert s.osc_history.shape == (lanes, 4, p.derived.osc_window_cycles)
        assert not s.osc_history.any()
        for name in ("sample", "vote_value"):  # no value held, none voted from
            arr = getattr(s, name)
            assert arr.shape == four and arr.dtype == np.float64 and np.isnan(arr).all(), name
        for name in ("range_count", "osc_count", "fault_count", "heal_count", "side",
                     "partner", "range_fault", "own", "pair", "osc_possible",
                     "osc_confirmed", "latched", "used", "filt", "bp_z1", "bp_z2"):  # fmt: skip
            arr = getattr(s, name)
            assert arr.shape == four and not arr.any(), name
        for name in ("split_count", "split_confirmed", "voted", "primed", "faded",
                     "fade_start", "fade_elapsed", "fade_active", "outage"):  # fmt: skip
            arr = getattr(s, name)
            assert arr.shape == (lanes,) and not arr.any(), name
        kinds = _kinds(s)
        assert {kinds[n] for n in _COUNTS} == {"i"}, kinds
        assert {kinds[n] for n in _FLAGS} == {"b"}, kinds
        assert {kinds[n] for n in _VALUES} == {"f"}, kinds
        # a busy bank's snapshot has exactly the same types
        busy = VoterBank(p, lanes=lanes)
        _busy_run(busy)
        later = busy.state
        for f in fields(s):
            assert getattr(later, f.name).dtype == getattr(s, f.name).dtype, f.name
        # and a power-on state restored into the busy bank makes it a new voter again
        busy.state = s
        fresh = VoterBank(p, lanes=lanes)
        x = np.tile(np.array(SPREAD), (30, lanes, 1))
        v, r = np.ones((30, lanes, 4), bool), np.zeros((30, lanes), bool)
        for a, b in zip(busy.run(x, v, r), fresh.run(x, v, r), strict=True):
            assert_same_fields(a, b, "after power-on restore")


# -- restore mid-fault, then continue (R-D-19) -------------------------------------------


def _restore_everywhere(p: Params, x: np.ndarray, v: np.ndarray, r: np.ndarray,
                        ahead: int = 2) -> None:  # fmt: skip
    """Snapshot an uninterrupted one-lane run after every cycle; restore each snapshot
    into another bank (whose own shortcut flags say something else) and step it on:
    its outputs and its state must be the uninterrupted run's, cycle for cycle."""
    bank = VoterBank(p)
    outs, states = [], []
    for k in range(len(x)):
        outs.append(bank.step(x[k], v[k], r[k]))
        states.append(bank.state)
    probe = VoterBank(p)
    for k in range(len(x) - ahead):
        probe.state = states[k]
        for j in range(k + 1, k + 1 + ahead):
            assert_same_fields(probe.step(x[j], v[j], r[j]), outs[j], (k, j))
            assert_same_fields(probe.state, states[j], (k, j))


FAST = {
    "range__persistence_s": 0.05,  # 5 cycles
    "split__persistence_s": 0.1,
    "oscillation__band_low_rad_s": 8.0,
    "oscillation__window_s": 0.8,
    "oscillation__confirm_s": 0.2,
    "consolidation__healing_s": 0.1,
    "fading__transition_s": 0.1,
}


def _scenario(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.tile(np.array(SPREAD), (n, 1))
    return x, np.ones((n, 4), bool), np.zeros(n, bool)


@req("R-D-19", "R-2.3.3-3", "R-D-12")
def test_restore_while_a_range_fault_counts_or_stands():
    """A restored range counter still running is cleared by an in-range sample, and a
    restored range fault is cleared by it at once and heals (R-D-12, 2.4)."""
    x, v, r = _scenario(90)
    x[5:8, 0] = 12.0  # 3 cycles out of range: counting, never declared
    x[20:32, 1] = -11.0  # declared after 5 cycles, then back in range
    v[26, 1] = False  # a sample with validity 0 leaves counter and fault as they are
    _restore_everywhere(params(**FAST), x, v, r)


@req("R-D-19", "R-2.3.5-3", "R-2.4-3", "R-D-6")
def test_restore_while_a_split_is_suspected_or_confirmed():
    """A restored split suspicion whose pairs rejoin is withdrawn (its counter zeroed),
    and a restored confirmed split fails the four signals until Reset (R-D-6)."""
    x, v, r = _scenario(100)
    x[:] = (3.0, 3.05, 3.1, 3.15)
    x[5:10, 2:] += 3.0  # suspected for 5 cycles, fewer than the persistence: withdrawn
    x[20:40, 2:] += 3.0  # confirmed after 10 cycles, stays confirmed after the pairs rejoin
    r[70] = True
    _restore_everywhere(params(**FAST), x, v, r)


@req("R-D-19", "R-2.3.4-6", "R-2.3.4-8", "R-D-14")
def test_restore_while_an_oscillatory_fault_is_possible_or_confirmed():
    """A restored possible or confirmed oscillatory fault ends when the signal stops
    oscillating (its window drains), without any other signal oscillating (R-D-14)."""
    n = 300
    k = np.arange(n)
    x, v, r = _scenario(n)
    wave = 3.0 * np.sin(2 * np.pi * 3.0 * k / 100.0)
    x[10:18, 0] += wave[10:18]  # a short burst: possible, withdrawn when the window drains
    x[120:180, 0] += wave[120:180]  # confirmed, then released
    _restore_everywhere(params(**FAST), x, v, r)


@req("R-D-19", "R-D-5", "R-2.4-2")
def test_restore_while_the_two_valid_rule_or_healing_holds_a_signal():
    """Restored with two valid signals of which one miscompares: the partner's failure
    ends when neither has its own indication any more (R-D-5), and latched signals go
    on healing (2.4) in the restored bank as they would have."""
    x, v, r = _scenario(100)
    v[:, 2:] = False  # signals 3 and 4 flagged for good: two valid signals
    x[10:40, 0] = 8.0  # signal 1 trips first (cycle 27): signal 2 fails through it
    x[40:, :2] = 5.5  # both at the held voted value: the indications clear (cycle 53), heal
    _restore_everywhere(params(**FAST, miscompare__filter_tau_s=0.2), x, v, r, ahead=1)


@req("R-D-19", "R-D-15")
def test_restore_while_a_consolidation_persistence_counts():
    """With a consolidation persistence time, a restored fault counter whose fault goes
    away before the time is up is zeroed, not left to latch a later fault early (R-D-15)."""
    x, v, r = _scenario(60)
    v[5:8, 0] = False  # a flagged fault for about 10 cycles, shorter than 0.3 s
    v[30:33, 1] = False
    _restore_everywhere(params(**FAST, consolidation__persistence_s=0.3), x, v, r)


# -- fading with a transition time of 0 (R-D-16) -----------------------------------------


@req("R-D-16")
def test_no_transition_time_fades_nothing_and_computes_no_invalid_number():
    """With transition_s 0 the faded output is the voted value in every cycle, also across
    changes of the signals used; no NaN is made on the way (every such cycle would warn,
    and under warnings-as-errors raise, in the gateway's loop)."""
    p0, pt = params(fading__transition_s=0.0), params()
    x, v, r = _scenario(60)
    x[20:40, 3] = 9.0  # out of the vote at once, failed later
    v[45:50, 1] = False
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for bank in (VoterBank(p0), VoterBank([p0, pt])):
            lanes = bank.lanes
            outs = bank.run(*tile_lanes(x, v, r, lanes))
            for o in outs:
                assert o.faded[0] == o.voted[0]
            assert any(o.faded[-1] != o.voted[-1] for o in outs) == (lanes == 2)


# -- a lane taken out of a mixed bank (R-D-19, R-D-20) ------------------------------------


def _lane(out: VoterOutput, lane: int) -> VoterOutput:
    """One lane of a bank's outputs, as a one-lane bank gives them."""
    return VoterOutput(**{f.name: getattr(out, f.name)[lane : lane + 1] for f in fields(out)})


@req("R-D-19", "R-D-20", "R-D-15")
def test_lane_taken_from_a_mixed_bank_goes_on_as_a_one_lane_voter():
    """A lane's state taken out of a bank whose lanes have other parameters and continued
    in a one-lane voter with its own parameters goes on exactly as that lane would have
    (R-D-19), whatever the other lanes' parameters (R-D-20); and both give the same
    outputs after the same reload to a consolidation persistence time (R-D-15)."""
    fast = {"range__persistence_s": 0.0, "consolidation__healing_s": 0.05}
    p0 = params(**fast)
    p3 = params(**fast, consolidation__persistence_s=0.03)  # 3 cycles
    n, cut = 40, 6
    x, v, r = _scenario(n)
    x[3:8, 0] = 12.0  # a range fault on signal 1 for 5 cycles, latched at once with p0
    mixed = VoterBank([p0, p3])
    for k in range(cut + 1):
        mixed.step(np.stack([x[k], x[k]]), np.stack([v[k], v[k]]), np.stack([r[k], r[k]]))
    alone = VoterBank(p0)
    alone.state = mixed.state.take([0])
    for k in range(cut + 1, n):
        both = mixed.step(np.stack([x[k], x[k]]), np.stack([v[k], v[k]]), np.stack([r[k], r[k]]))
        assert_same_fields(alone.step(x[k], v[k], r[k]), _lane(both, 0), k)
    # a reload of both to a persistence of 3 cycles at once followed by a range fault of
    # 2 cycles: shorter than the persistence, it must not fail the signal
    a, b = VoterBank(p3), VoterBank(p3)
    a.state, b.state = alone.state, mixed.state.take([0])
    y, w, q = _scenario(20)
    y[0:2, 0] = -12.0  # from the first cycle after the reload
    for k in range(20):
        assert_same_fields(a.step(y[k], w[k], q[k]), b.step(y[k], w[k], q[k]), ("reload", k))
    assert_same_fields(alone.state, mixed.state.take([0]), "continued")
