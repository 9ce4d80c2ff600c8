"""Edges of the voter's rules that mutation testing (bench/mutation.py) showed untested.

Each test names its requirement: the boundaries of the split conditions, the
counters a Reset must zero while they are running, the rules' behaviour per
lane when lanes differ, the two-valid rule when one signal trips first, and
the state snapshot. Parameters are the paper's unless a test says otherwise.
"""

from __future__ import annotations

import numpy as np
import pytest
from kit.voter import assert_same_fields, constant, drive, params

from gateway.voter import BankState, VoterBank
from gateway.voter.window import SlidingCount

req = pytest.mark.req
SPREAD = (2.9, 3.0, 3.2, 3.4)


def _per_lane_equal(p, x, v, r) -> None:
    """A multi-lane run gives every lane exactly what a one-lane bank gives it."""
    lanes = x.shape[1]
    outs = VoterBank(p, lanes=lanes).run(x, v, r)
    for b in range(lanes):
        alone = VoterBank(p).run(x[:, b], v[:, b], r[:, b])
        for k, (o, a) in enumerate(zip(outs, alone, strict=True)):
            for name in o.__dataclass_fields__:
                assert (getattr(o, name)[b] == getattr(a, name)[0]).all(), (b, k, name)


# -- 2.3.5: the boundaries of conditions 2 and 3 ------------------------------------------


@req("R-2.3.5-1")
def test_split_at_exactly_half_the_greater_threshold():
    """Condition 2 is "greater than or equal to": a distance of exactly large/2 counts."""
    p = params()  # large 2.0, small 0.2; the values below are exact in binary
    x = constant(30, (1.0, 1.0, 1.0, 1.0))
    x[10:] = (0.0, 0.125, 2.125, 2.25)  # median 1.125: distances 1.125, 1.0, 1.0, 1.125
    assert _split(p, x)
    x[10:] = (0.0, 0.125, 2.0625, 2.1875)  # the middle two 1.9375 apart: no split
    assert not _split(p, x)


@req("R-2.3.5-1")
def test_split_when_the_spread_of_distances_equals_the_smaller_threshold():
    """Condition 3 "does not exceed ... by a magnitude greater than": equal is a split."""
    p = params(split__small_threshold=0.25)
    x = constant(30, (1.75, 1.75, 1.75, 1.75))
    x[10:] = (0.0, 0.25, 3.25, 3.5)  # distances 1.75, 1.5, 1.5, 1.75: spread 0.25
    assert _split(p, x)
    x[10:] = (0.0, 0.375, 3.125, 3.5)  # spread 0.375
    assert not _split(p, x)


def _split(p, x) -> bool:
    return bool(drive(p, x).split_suspected[10:].all())


@req("R-2.3.5-1", "R-2.3.5-3", "R-D-6")
def test_split_is_decided_lane_by_lane():
    p = params(split__persistence_s=0.05)
    n = 40
    x = np.tile(np.array(SPREAD), (n, 4, 1))
    x[10:, 0] = (0.0, 0.1, 3.0, 3.1)  # a split
    x[10:, 1] = (0.0, 0.1, 1.5, 1.6)  # pairs too close
    x[10:, 2] = (0.0, 0.5, 3.0, 3.1)  # a pair too wide
    x[20:, 3] = (0.0, 0.1, 3.0, 3.1)  # a split later
    v = np.ones((n, 4, 4), bool)
    r = np.zeros((n, 4), bool)
    r[30, 0] = True
    _per_lane_equal(p, x, v, r)


# -- Reset zeroes the counters that are running ---------------------------------------------


@req("R-2.3.5-5", "R-D-8")
def test_reset_while_a_split_is_suspected_restarts_its_persistence():
    p = params()  # persistence 0.5 s
    n = 300
    x = constant(n, SPREAD)
    x[100:] = (0.0, 0.1, 3.0, 3.1)
    r = np.zeros(n, bool)
    r[130] = True
    tr = drive(p, x, reset=r)
    assert tr.split_suspected[100:180].all() and not tr.split_confirmed[:180].any()
    assert tr.split_confirmed[180:].all(), "50 cycles counted from the Reset cycle"


@req("R-2.3.4-8", "R-D-8")
def test_reset_while_an_oscillation_is_possible_restarts_its_confirmation():
    p = params(oscillation__confirm_s=0.5)
    n = 600
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 1] += 1.6 * np.sin(14.0 * np.arange(n) / 100)
    first = drive(p, x)
    k_p = int(np.argmax(first.osc_possible[:, 1]))
    r = np.zeros(n, bool)
    r[k_p + 20] = True
    tr = drive(p, x, reset=r)
    assert not tr.osc_possible[k_p + 20].any(), "Reset removes the possible fault"
    assert tr.osc_possible[k_p + 21, 1]
    k_c = int(np.argmax(tr.osc[:, 1]))
    assert k_c == k_p + 21 + 50, "the confirmation counts again from the Reset"


@req("R-2.3.4-8", "R-D-8", "R-D-14")
def test_reset_per_lane_clears_only_the_reset_lanes_oscillation():
    p = params(oscillation__confirm_s=0.3)
    n = 400
    sine = 1.6 * np.sin(14.0 * np.arange(n) / 100)
    x = np.full((n, 3, 4), 3.0)
    x[:, 0, 1] += sine
    x[:, 1, 1] += sine
    v = np.ones((n, 3, 4), bool)
    r = np.zeros((n, 3), bool)
    r[150, 0] = True
    r[250, 2] = True  # a lane with nothing to clear
    _per_lane_equal(p, x, v, r)


@req("R-D-14", "R-2.3.4-6")
def test_a_released_oscillatory_fault_needs_the_full_confirmation_again():
    p = params(oscillation__confirm_s=0.4, consolidation__healing_s=0.0)
    n = 1400
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    t = np.arange(n) / 100
    on = (t < 3.0) | (t >= 8.0)  # oscillates, stops for 5 s, oscillates again
    x[on, 1] += 1.6 * np.sin(14.0 * t[on])
    tr = drive(p, x)
    poss = tr.osc_possible[:, 1]
    conf = tr.osc[:, 1]
    k_c1 = int(np.argmax(conf))
    k_free = k_c1 + int(np.argmax(~conf[k_c1:]))
    assert k_free < 800 and not conf[k_free:800].any()
    k_p2 = 800 + int(np.argmax(poss[800:]))
    k_c2 = 800 + int(np.argmax(conf[800:]))
    assert k_c2 - k_p2 == 40, "possible for the whole confirmation time again"


@req("R-D-8", "R-D-15")
def test_reset_zeroes_the_consolidation_persistence_counter():
    """A flagged fault survives a Reset, but its consolidation persistence restarts."""
    p = params(consolidation__persistence_s=0.05, flagged__window_cycles=1,
               flagged__min_valid_cycles=1)  # fmt: skip
    n = 40
    v = np.ones((n, 4), bool)
    v[10:, 0] = False  # flagged from cycle 10: invalid after 5 more cycles
    r = np.zeros(n, bool)
    r[13] = True
    tr = drive(p, constant(n, SPREAD), v, r)
    assert tr.flagged[10:, 0].all()
    assert tr.valid[:18, 0].all(), "counted again from the Reset cycle: 13 + 5"
    assert not tr.valid[18:, 0].any()


@req("R-2.4-4", "R-D-8", "R-D-15")
def test_reset_in_one_lane_leaves_the_others_consolidation_persistence_running():
    p = params(consolidation__persistence_s=0.05, flagged__window_cycles=1,
               flagged__min_valid_cycles=1)  # fmt: skip
    n = 40
    x = np.tile(np.array(SPREAD), (n, 2, 1))
    v = np.ones((n, 2, 4), bool)
    v[10:, :, 0] = False  # both lanes count the flagged fault's persistence from cycle 10
    r = np.zeros((n, 2), bool)
    r[13, 1] = True  # only lane 1's counter restarts
    _per_lane_equal(p, x, v, r)


@req("R-D-15")
def test_consolidation_persistence_of_one_cycle():
    p = params(consolidation__persistence_s=0.01, range__persistence_s=0.0)
    x = constant(20, SPREAD)
    x[5, 0] = 10.5  # one cycle: shorter than the persistence
    x[10:12, 0] = 10.5  # two cycles: dropped in the second
    tr = drive(p, x)
    assert tr.range[5, 0] and tr.valid[5:11, 0].all()
    assert not tr.valid[11, 0]


@req("R-D-8", "R-D-9")
def test_healing_counter_back_to_zero_once_healed_and_after_reset():
    p = params(range__persistence_s=0.0, consolidation__healing_s=0.1)
    bank = VoterBank(p)
    x = constant(40, SPREAD)
    x[5:10, 0] = 10.5
    drive(p, x, bank=bank)
    assert (bank.state.heal_count == 0).all() and (bank.state.fault_count == 0).all()
    x2 = constant(5, SPREAD)
    x2[0, 0] = 10.5
    drive(p, x2[:3], bank=bank)
    assert bank.state.heal_count[0, 0] == 2
    drive(p, x2[3:4], reset=[True], bank=bank)
    assert (bank.state.heal_count == 0).all()


@req("R-2.3.3-5", "R-D-8")
def test_reset_in_one_lane_of_several_out_of_range():
    p = params(range__persistence_s=0.1)
    n = 60
    x = np.tile(np.array(SPREAD), (n, 3, 1))
    x[5:, :, 0] = 10.5
    v = np.ones((n, 3, 4), bool)
    r = np.zeros((n, 3), bool)
    r[30, 1] = True
    _per_lane_equal(p, x, v, r)


# -- 2.3.3: the range persistence restarts with an accepted sample ----------------------------


@req("R-2.3.3-3", "R-D-12")
def test_range_persistence_counts_an_uninterrupted_condition_only():
    p = params(range__persistence_s=0.2)
    n = 120
    x = constant(n, SPREAD)
    x[10:25, 0] = 10.5  # 15 cycles out
    x[26:41, 0] = 10.5  # one cycle in, 15 out: never 20 in a row
    x[50:71, 0] = 10.5  # 21 in a row: declared in the 21st (cycle 70)
    tr = drive(p, x)
    assert not tr.range[:70].any()
    assert tr.range[70, 0]


# -- 2.3.2: the thresholds, exactly at their values ---------------------------------------


def _exact_filter(**overrides):
    """A filter time constant so short that its gain is exactly 1.0: the filtered value
    is then exactly this cycle's distance from the previous voted value."""
    p = params(miscompare__filter_tau_s=1e-4, **overrides)
    assert p.derived.miscompare_gain == 1.0
    return p


@req("R-2.3.2-2")
def test_instantaneous_miscompare_needs_a_distance_greater_than_the_threshold():
    p = params()  # instantaneous threshold 2.0
    x = constant(20, (3.0, 3.0, 3.0, 3.0))
    x[10:, 0] = 5.0  # exactly 2.0 from the previous voted value 3.0: not greater
    tr = drive(p, x)
    assert not tr.inst[10:12].any() and (tr.quality[10:12] == 4).all()
    x[10:, 0] = 5.0 + 2**-50  # just beyond
    tr = drive(p, x)
    assert tr.inst[10, 0] and tr.quality[10] == 3


@req("R-2.3.2-3")
def test_persistent_fault_needs_a_filtered_value_greater_than_the_upper_threshold():
    p = _exact_filter()  # ON 1.5
    x = constant(40, (3.0, 3.0, 3.0, 3.0))
    x[10:, 0] = 4.5  # the filtered value is exactly 1.5: not greater
    tr = drive(p, x)
    assert not tr.miscompare.any() and tr.valid.all()
    x[10:, 0] = 4.5 + 2**-50
    tr = drive(p, x)
    assert tr.miscompare[10, 0] and not tr.valid[10, 0]


@req("R-2.3.2-4")
def test_persistent_fault_stays_while_the_filtered_value_equals_the_lower_threshold():
    p = _exact_filter()  # ON 1.5, OFF 1.0
    x = constant(40, (3.0, 3.0, 3.0, 3.0))
    x[10:, 0] = 5.0  # 2.0 from the vote: declared at once
    x[12:, 0] = 4.0  # exactly 1.0: not smaller than the lower threshold
    tr = drive(p, x)
    assert tr.miscompare[10:, 0].all()
    x[12:, 0] = 4.0 - 2**-50  # just below: removed
    tr = drive(p, x)
    assert tr.miscompare[10:12, 0].all() and not tr.miscompare[12:, 0].any()


# -- 2.3.2: the two-valid rule ----------------------------------------------------------------


@req("R-2.3.2-6", "R-D-5")
def test_three_valid_one_miscompare_fails_only_that_one():
    p = params(miscompare__instant_threshold=50.0, consolidation__healing_s=0.0)
    n = 600
    for invalid in (3, 0):  # the one that miscompares is the first or the last valid one
        v = np.ones((n, 4), bool)
        v[:, invalid] = False
        x = constant(n, (3.0, 3.0, 3.0, 3.0))
        bad = 1 if invalid == 3 else 3
        x[:, bad] = 6.0
        tr = drive(p, x, v)
        assert tr.miscompare[-1, bad] and not tr.valid[-1, bad]
        others = [i for i in range(4) if i not in (bad, invalid)]
        assert tr.valid[:, others].all() and not tr.miscompare[:, others].any()


@req("R-2.3.2-6", "R-D-5")
@pytest.mark.parametrize("leader", [0, 1])
def test_two_valid_the_one_that_trips_first_fails_its_partner_at_once(leader):
    """Signal `leader` has a filter history; when the two diverge it trips first."""
    p = params(miscompare__instant_threshold=50.0, miscompare__filter_tau_s=0.5)
    n = 900
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:300, leader] = 4.2  # 1.2 from the vote: its filter settles between OFF and ON
    v = np.ones((n, 4), bool)
    v[300:, 2:] = False  # only signals 1 and 2 valid from 3 s
    x[310:, 0] = 1.0  # then they split symmetrically, 2.0 from their mean 3.0
    x[310:, 1] = 5.0
    tr = drive(p, x, v)
    k = int(np.argmax(tr.miscompare[:, 0] | tr.miscompare[:, 1]))
    assert k > 310
    assert tr.miscompare[k, leader] and tr.miscompare[k, 1 - leader]
    assert not tr.valid[k, 0] and not tr.valid[k, 1] and tr.quality[k] == 0


@req("R-D-5")
def test_partner_stays_failed_while_the_other_still_miscompares():
    p = params(miscompare__instant_threshold=50.0, miscompare__filter_tau_s=0.2,
               consolidation__healing_s=0.0)  # fmt: skip
    n = 1500
    v = np.ones((n, 4), bool)
    v[:, 2:] = False
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[100:, 0] = 6.0  # both trip (mean 4.5, each 1.5 away ... and beyond)
    x[100:, 1] = 2.9
    tr = drive(p, x, v)
    k = int(np.argmax(tr.quality[100:] == 0)) + 100
    frozen = tr.voted[k]
    x2 = x.copy()
    x2[k + 1 :, 1] = frozen  # signal 2 back on the frozen vote: its own indication clears
    tr2 = drive(p, x2, v)
    own2_clear = k + 200
    assert tr2.miscompare[own2_clear:, 0].all(), "signal 1 still miscompares"
    assert not tr2.valid[own2_clear:, 1].any(), "so its partner stays failed"


@req("R-2.3.2-10", "R-D-5", "R-D-8")
def test_reset_clears_the_partner_failure():
    p = params(miscompare__filter_tau_s=0.2, consolidation__healing_s=100.0)
    n = 400
    v = np.ones((n, 4), bool)
    v[:, 2:] = False
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[50:, 0] = 7.0  # 2.0 from the mean of the two
    r = np.zeros(n, bool)
    r[300] = True
    tr = drive(p, x, v, r)
    assert not tr.valid[299, :2].any()
    assert tr.valid[300, :2].all() and not tr.miscompare[300].any()
    lanes = 2
    xl = np.stack([x, x], axis=1)
    vl = np.stack([v, v], axis=1)
    rl = np.zeros((n, lanes), bool)
    rl[300, 0] = True
    _per_lane_equal(p, xl, vl, rl)


@req("R-2.3.2-6", "R-D-5", "R-D-8")
def test_two_valid_rule_is_applied_lane_by_lane():
    """A lane's two-valid rule touches no other lane: not a lane of four valid signals
    whose last one trips, nor a lane whose partner failure runs while another lane is
    reset."""
    p = params(miscompare__instant_threshold=50.0, miscompare__filter_tau_s=0.2,
               consolidation__healing_s=0.0)  # fmt: skip
    n = 700
    x = np.full((n, 3, 4), 3.0)
    v = np.ones((n, 3, 4), bool)
    r = np.zeros((n, 3), bool)
    # lane 0: two valid signals; both trip, then signal 2 comes back to the frozen vote
    # and fails only through signal 1, which still miscompares
    v[:, 0, 2:] = False
    x[100:, 0, 0] = 6.0
    x[100:, 0, 1] = 2.9
    alone = drive(p, x[:, 0], v[:, 0])
    k = int(np.argmax(alone.quality[100:] == 0)) + 100
    x[k + 1 :, 0, 1] = alone.voted[k]
    alone = drive(p, x[:, 0], v[:, 0])
    assert alone.miscompare[k + 200 :, 0].all(), "signal 1 still miscompares"
    assert not alone.valid[k + 200 :, 1].any(), "so signal 2 stays failed through it"
    # lane 1: four valid signals, the last one trips while lane 0 has two valid
    x[100:, 1, 3] = 6.0
    # lane 2: reset while lane 0's partner failure runs
    r[k + 200, 2] = True
    _per_lane_equal(p, x, v, r)


# -- 2.3.4: a half cycle, exactly at the threshold -------------------------------------------


def _osc_possible_after(y: float, side: int) -> bool:
    """Signal 1's band-pass output is exactly ``y`` this cycle, last seen on ``side``,
    with one half cycle in its window already: is a possible oscillation indicated?

    The state is set through the snapshot (R-D-19): a band-pass at rest on 0.0 whose
    first delay holds ``y``, so that ``b0 * 0.0 + z1`` is ``y`` exactly. With the
    paper's parameters two half cycles in the window make an oscillation.
    """
    p = params()
    assert p.derived.osc_half_cycles == 2
    bank = VoterBank(p)
    bank.run(np.zeros((20, 4)), np.ones((20, 4), bool), np.zeros(20, bool))
    st = bank.state
    st.bp_z1[0, 0] = y
    st.side[0, 0] = side
    st.osc_history[0, 0, -1] = True
    bank.state = st
    return bool(bank.step(np.zeros(4), np.ones(4, bool), False).osc_possible[0, 0])


@req("R-2.3.4-3", "R-D-7", "R-D-19")
def test_half_cycle_counted_only_beyond_the_threshold():
    """ "surpasses the oscillation detection threshold": reaching it is not a crossing."""
    eps = 2**-52
    assert _osc_possible_after(1.0 + eps, side=-1)
    assert not _osc_possible_after(1.0, side=-1)
    assert _osc_possible_after(-1.0 - eps, side=1)
    assert not _osc_possible_after(-1.0, side=1)


@req("R-D-7", "R-D-19")
def test_first_excursion_of_either_sign_is_not_a_half_cycle():
    """A half cycle goes from beyond one threshold to beyond the other: the first
    excursion, from no side yet, counts nothing, below as above."""
    assert not _osc_possible_after(-2.0, side=0)
    assert not _osc_possible_after(2.0, side=0)
    assert _osc_possible_after(-2.0, side=1) and _osc_possible_after(2.0, side=-1)


@req("R-2.3.1-1", "R-2.3.1-2", "R-D-19")
def test_windows_of_different_lengths_per_lane_through_steady_cycles():
    """Lanes with other flagged window lengths share one ring: long quiet stretches
    (every window full, a cycle that changes nothing) and then invalid samples again
    count each lane's window as a one-lane bank does."""
    p_long = params()  # window 10, 8 valid needed
    p_short = params(flagged__window_cycles=4, flagged__min_valid_cycles=3)
    n = 80
    x = np.tile(np.array(SPREAD), (n, 2, 1))
    v = np.ones((n, 2, 4), bool)
    v[2:5, 1, 0] = False  # the short lane's ring keeps these beyond its window
    # every window full from cycle 10: two quiet cycles, then the long lane changes
    v[12:14, 0, 1] = False
    v[14:17, 1, 0] = False  # and the short lane is flagged after two
    v[60:63, 1, 0] = False  # again after a long quiet stretch
    v[65:68, 0, 1] = False
    r = np.zeros((n, 2), bool)
    outs = VoterBank([p_long, p_short]).run(x, v, r)
    for b, p in enumerate((p_long, p_short)):
        alone = VoterBank(p).run(x[:, b], v[:, b], r[:, b])
        for k, (o, a) in enumerate(zip(outs, alone, strict=True)):
            for name in o.__dataclass_fields__:
                assert (getattr(o, name)[b] == getattr(a, name)[0]).all(), (b, k, name)
    assert any(o.flagged[1, 0] for o in outs[14:18]) and any(o.flagged[1, 0] for o in outs[60:64])


@req("R-2.3.1-1", "R-2.3.1-2")
def test_flagged_window_refills_after_every_signal_was_invalid():
    """Every window empty (all signals invalid a whole window), then all valid again:
    the counts rise and the flagged faults clear after ``min_valid_cycles``. Re-acquisition
    off: with it, this outage of 15 cycles would restart the voter (R-D-21)."""
    p = params(reacquisition__enabled=False)  # window 10, 8 valid needed
    n = 60
    v = np.ones((n, 4), bool)
    v[10:25] = False
    tr = drive(p, constant(n, SPREAD), v)
    assert tr.flagged[24].all()
    assert tr.flagged[25:32].all() and not tr.flagged[32:].any()


def _after_old_events(history: bool | str, burst: np.ndarray) -> list:
    """Outputs of a bank whose oscillation windows held ``history`` for every signal
    (True: a half cycle every cycle; "one": a single one) 250 quiet cycles ago, then
    ``burst`` on signal 1."""
    p = params()
    bank = VoterBank(p)
    bank.run(np.zeros((20, 4)), np.ones((20, 4), bool), np.zeros(20, bool))
    st = bank.state
    if history is True:
        st.osc_history[:] = True
    elif history == "one":
        st.osc_history[0, :, -1] = True
    bank.state = st
    x = np.zeros((250 + len(burst), 4))
    x[250:, 0] = burst
    n = len(x)
    return bank.run(x, np.ones((n, 4), bool), np.zeros(n, bool))


@req("R-2.3.4-3", "R-2.3.4-4", "R-D-7")
@pytest.mark.parametrize("history", [True, "one"])
def test_half_cycles_that_left_the_window_count_no_more(history):
    """Half cycles older than the window (all of them, or one) are forgotten even when
    nothing happens for a long time: a later oscillation of one signal is judged as
    with empty windows, a lone half cycle (a pulse) and a real oscillation alike."""
    k = np.arange(100)
    pulse = np.where(k < 5, 5.0, 0.0)
    sine = 1.6 * np.sin(14.0 * k / 100)
    for burst, oscillates in ((pulse, False), (sine, True)):
        old = _after_old_events(history, burst)
        fresh = _after_old_events(False, burst)
        assert any(o.osc_possible[0, 0] for o in fresh) == oscillates
        for a, b in zip(old, fresh, strict=True):
            for name in a.__dataclass_fields__:
                assert (getattr(a, name) == getattr(b, name)).all(), name


# -- 2.3.4: three valid signals, one oscillating ----------------------------------------------


@req("R-2.3.4-4")
def test_three_valid_one_oscillating_is_a_fault():
    """ "two or three signals are also valid but do not oscillate": two calm ones suffice."""
    p = params(oscillation__confirm_s=0.3, miscompare__persistent_on=40.0,
               miscompare__persistent_off=30.0)  # fmt: skip
    n = 600
    v = np.ones((n, 4), bool)
    v[:, 3] = False
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 0] += 1.6 * np.sin(14.0 * np.arange(n) / 100)
    tr = drive(p, x, v)
    assert tr.osc_possible[:, 0].any() and tr.osc[:, 0].any()


@req("R-2.5-1", "R-2.5-3")
@pytest.mark.parametrize("lanes", [5, 40])
def test_median_of_an_odd_count_is_the_middle_value_itself(lanes):
    """With 1 or 3 signals the median is one of them, exactly: even for the smallest
    subnormal, which half of, plus half of, would round to 0."""
    tiny = 5e-324
    p = params(miscompare__instant_threshold=50.0)
    x = np.tile(np.array([tiny, 3 * tiny, 5 * tiny, 7 * tiny]), (3, lanes, 1))
    v = np.ones((3, lanes, 4), bool)
    v[:, ::2, 1:] = False  # one valid signal: tiny
    v[:, 1::2, 3] = False  # three valid: the middle one is 3 tiny
    outs = VoterBank(p, lanes=lanes).run(x, v, np.zeros((3, lanes), bool))
    last = outs[-1]
    assert (last.voted[::2] == tiny).all() and (last.quality[::2] == 1).all()
    assert (last.voted[1::2] == 3 * tiny).all() and (last.quality[1::2] == 3).all()


@req("R-2.5-1", "R-2.5-3")
@pytest.mark.parametrize("lanes", [1, 5, 40])
def test_median_of_an_even_count_stays_between_the_middle_pair(lanes):
    """With 2 or 4 signals the median is the mean of the middle pair, and never outside
    it: ``0.5*a + 0.5*b`` of two equal subnormals with an odd last bit rounds past them
    (Hypothesis found 7.210196715134e-312 voted from four 7.21019671513e-312)."""
    x0 = 7.21019671513e-312
    assert 0.5 * x0 + 0.5 * x0 != x0  # the rounding this test is about
    p = params(miscompare__instant_threshold=50.0)
    x = np.full((3, lanes, 4), x0)
    v = np.ones((3, lanes, 4), bool)
    v[:, ::2, 2:] = False  # two valid signals in every other lane, four in the rest
    outs = VoterBank(p, lanes=lanes).run(x, v, np.zeros((3, lanes), bool))
    last = outs[-1]
    assert (last.voted == x0).all()
    assert (last.quality[::2] == 2).all() and (last.quality[1::2] == 4).all()


@req("R-2.5-1", "R-2.5-3", "R-2.5-4")
@pytest.mark.parametrize("lanes", [5, 40])
def test_many_lanes_all_four_used_vote_as_each_lane_alone(lanes):
    """The shortcut for more than four lanes that all use four signals (a sweep's
    steady state) votes what a one-lane bank votes; then one lane loses a signal."""
    p = params()
    n = 30
    rng = np.random.default_rng(lanes)
    x = np.repeat(np.round(3.0 + rng.normal(0, 0.2, (1, lanes, 4)), 2), n, axis=0)
    v = np.ones((n, lanes, 4), bool)
    v[20:, 1, 0] = False  # flagged after the window: that lane votes three
    r = np.zeros((n, lanes), bool)
    outs = VoterBank(p, lanes=lanes).run(x, v, r)
    assert (outs[10].quality == 4).all() and outs[-1].quality[1] == 3
    _per_lane_equal(p, x, v, r)


# -- R-D-18: the messages name the expected shapes ---------------------------------------------


@req("R-D-18")
def test_shape_messages_of_one_and_several_lanes():
    one, two = VoterBank(params()), VoterBank(params(), lanes=2)
    with pytest.raises(ValueError, match=r"^reset must have shape \(1,\) \(lanes\) or \(\) \(one "
                       r"lane\), got \(2,\)$"):  # fmt: skip
        one.step(SPREAD, [1, 1, 1, 1], [0, 0])
    with pytest.raises(ValueError, match=r"^values must have shape \(1, 4\) \(lanes x signals\) "
                       r"or \(4,\) \(signals\), got \(3,\)$"):  # fmt: skip
        one.step([1.0, 2.0, 3.0], [1, 1, 1, 1], 0)
    with pytest.raises(ValueError, match=r"^values must have shape \(2, 4\) \(lanes x signals\), "
                       r"got \(4,\)$"):  # fmt: skip
        two.step(np.array(SPREAD), np.ones((2, 4), bool), np.zeros(2, bool))
    with pytest.raises(ValueError, match=r"^reset must have shape \(2,\) \(lanes\), got \(\)$"):
        two.step(np.tile(SPREAD, (2, 1)), np.ones((2, 4), bool), np.False_)


# -- R-D-19: the state snapshot ------------------------------------------------------------


def _history_bank(window: int, osc_window_s: float) -> VoterBank:
    return VoterBank(params(flagged__window_cycles=window, flagged__min_valid_cycles=1,
                            oscillation__window_s=osc_window_s))  # fmt: skip


@req("R-D-19")
def test_take_and_join_states_of_different_window_lengths():
    a, b = _history_bank(3, 2.0), _history_bank(6, 2.5)
    v = np.ones((1, 4), bool)
    v[0, 1] = False
    for bank in (a, b):
        for k in range(5):
            bank.step(np.array([SPREAD]), v if k == 3 else np.ones((1, 4), bool), [False])
    sa, sb = a.state, b.state
    assert sa.flag_history.shape == (1, 4, 3) and sb.flag_history.shape == (1, 4, 6)
    joined = BankState.join([sa, sb])
    assert joined.lanes == 2 and joined.flag_history.shape == (2, 4, 6)
    # the shorter window is padded at its oldest end: with ones for validities ...
    assert joined.flag_history[0, :, :3].all()
    assert (joined.flag_history[0, :, 3:] == sa.flag_history[0]).all()
    assert (joined.flag_history[1] == sb.flag_history[0]).all()
    # ... and with no oscillation events for the oscillation window
    assert joined.osc_history.shape == (2, 4, 250)
    assert not joined.osc_history[0, :, :50].any()
    assert (joined.osc_history[0, :, 50:] == sa.osc_history[0]).all()
    # windows one entry apart are padded too
    c = _history_bank(4, 2.0)
    c.step(np.array([SPREAD]), np.ones((1, 4), bool), [False])
    near = BankState.join([sa, c.state])
    assert near.flag_history.shape == (2, 4, 4) and near.flag_history[0, :, 0].all()
    back = joined.take([1, 0])
    assert (back.flag_history[1] == joined.flag_history[0]).all()
    assert back.take([]).lanes == 0
    with pytest.raises(ValueError, match=r"^BankState\.join needs at least one state$"):
        BankState.join([])


@req("R-D-19")
def test_window_history_oldest_first_and_restore_into_other_lengths():
    w = SlidingCount(1, np.array([4]), fill=True)
    pushes = [False, True, False, False, True, True]  # wraps the ring once
    for value in pushes:
        w.push(np.full((4, 1), value))
    assert w.history()[0, 0].tolist() == pushes[-4:]
    for length, fill in ((6, True), (3, True), (6, False)):
        other = SlidingCount(1, np.array([length]), fill=fill)
        other.restore(w.history())
        kept = pushes[-4:][-length:]
        want = [fill] * (length - len(kept)) + kept
        assert other.history()[0, 0].tolist() == want
        assert other.count[0, 0] == sum(want)
        other.push(np.full((4, 1), True))
        assert other.history()[0, 0].tolist() == [*want[1:], True]
        assert other.count[0, 0] == sum(want[1:]) + 1


@req("R-D-19")
def test_state_into_a_two_lane_bank_of_other_parameters_continues_each_lane():
    pa = params(flagged__window_cycles=4, flagged__min_valid_cycles=3)
    pb = params(flagged__window_cycles=8, flagged__min_valid_cycles=6)
    rng = np.random.default_rng(3)
    n = 80
    x = 3.0 + rng.normal(0, 0.05, (n, 4))
    v = rng.random((n, 4)) < 0.8
    v[0] = True
    a, b = VoterBank(pa), VoterBank(pb)
    drive(pa, x[:40], v[:40], bank=a)
    drive(pb, x[:40], v[:40], bank=b)
    both = VoterBank([pa, pb])
    both.state = BankState.join([a.state, b.state])
    outs = both.run(np.stack([x[40:], x[40:]], 1), np.stack([v[40:], v[40:]], 1),
                    np.zeros((40, 2), bool))  # fmt: skip
    ta, tb = drive(pa, x[40:], v[40:], bank=a), drive(pb, x[40:], v[40:], bank=b)
    for k, o in enumerate(outs):
        assert (o.flagged[0] == ta.flagged[k]).all() and (o.flagged[1] == tb.flagged[k]).all()
        assert o.voted[0] == ta.voted[k] and o.voted[1] == tb.voted[k]


# -- VoterBank.step: its shortcuts must give what the rules give ---------------------------------

SPLIT = (0.0, 0.125, 2.125, 2.25)  # median 1.125: distances 1.125, 1.0, 1.0, 1.125


@req("R-D-18")
def test_step_takes_lists_and_arrays_mixed_and_checks_what_is_no_float_or_bool_array():
    """Any mix of lists and arrays is accepted; a non-float64 or non-bool array is checked.

    Only float64 values with bool validities and Reset of the bank's shapes skip the checks:
    an object array of values or an integer Reset array must still be refused with the
    one-line message naming the bad value.
    """
    p = params()
    x = [list(SPREAD)]
    ones, no = np.ones((1, 4), bool), np.zeros(1, bool)
    want = VoterBank(p).step(np.array(x), ones, no)
    for values, validities, reset in (
        (x, ones, no),
        (np.array(x), [[1, 1, 1, 1]], no),
        (np.array(x), ones, [0]),
        (np.array(x), np.ones((1, 4), np.int64), np.zeros(1, np.int64)),
    ):
        assert_same_fields(VoterBank(p).step(values, validities, reset), want)
    bank = VoterBank(p)
    bad_values = np.array([["x", 3.0, 3.0, 3.0]], dtype=object)
    with pytest.raises(ValueError, match=r"^values must be real numbers, got 'x' \(str\)$"):
        bank.step(bad_values, ones, no)
    with pytest.raises(ValueError, match=r"^reset must be 0/1 or booleans, got 2$"):
        bank.step(np.array(x), ones, np.array([2]))
    with pytest.raises(ValueError, match=r"^validities must be 0/1 or booleans, got 2$"):
        bank.step(np.array(x), np.array([[1, 2, 1, 1]]), no)


@req("R-D-14", "R-D-11")
def test_band_pass_untouched_without_a_value_and_steady_from_the_first_sample():
    """docs/voter.md 3.2: no value, the filter state is left untouched (power-on zeros);
    the first accepted sample sets the steady state of a constant input, so a constant
    signal leaves the state unchanged from that cycle on (its offset does not ring)."""
    bank = VoterBank(params())
    n, arrive = 30, 6
    x = constant(n, (3.0, 3.2, 2.9, 7.5))
    v = np.ones((n, 4), bool)
    v[:arrive, 3] = False
    z = []
    for k in range(n):
        bank.step(x[k : k + 1], v[k : k + 1], np.zeros(1, bool))
        s = bank.state
        z.append(np.stack([s.bp_z1[0], s.bp_z2[0]]))
    assert all((zk[:, 3] == 0.0).all() for zk in z[:arrive]), "no value: state untouched"
    for k in range(n):
        assert (z[k][:, :3] == z[-1][:, :3]).all(), k
        if k >= arrive:
            assert (z[k][:, 3] == z[-1][:, 3]).all(), k
    assert (z[-1] != 0.0).all()


@req("R-2.3.5-1", "R-D-20")
def test_split_at_negative_values_beside_a_lane_whose_signal_never_had_a_value():
    """Conditions 2 and 3 hold at any offset, and one lane's signal without a value (no
    sample: NaN inside) does not hide another lane's split."""
    p = params()
    n = 30
    x = np.full((n, 2, 4), 3.0)
    x[:, 0] = -2.875
    x[10:, 0] = (-4.0, -3.875, -1.875, -1.75)  # median -2.875: distances 1.125, 1, 1, 1.125
    v = np.ones((n, 2, 4), bool)
    v[:, 1, 0] = False
    r = np.zeros((n, 2), bool)
    outs = VoterBank(p, lanes=2).run(x, v, r)
    split0 = np.array([o.split_suspected[0] for o in outs])
    assert split0[10:].all() and not split0[:10].any()
    assert not any(o.split_suspected[1] for o in outs)
    _per_lane_equal(p, x, v, r)


@req("R-2.3.5-3", "R-D-9")
def test_split_persistence_counts_again_after_one_cycle_without_the_scenario():
    """The suspicion is confirmed only if the scenario "remains the same" for the whole
    persistence: one cycle without it zeroes the counter (docs/voter.md 6b.2)."""
    p = params()  # split persistence 0.5 s: 50 cycles
    x = constant(150, (1.0, 1.0, 1.0, 1.0))
    x[10:40] = SPLIT
    x[41:] = SPLIT  # cycle 40: all four at the held vote, no scenario
    tr = drive(p, x)
    assert tr.split_suspected[10:40].all() and not tr.split_suspected[40]
    assert tr.split_suspected[41:91].all()
    assert not tr.split_confirmed[:91].any() and tr.split_confirmed[91:].all()


@req("R-2.3.5-2", "R-D-13")
def test_no_split_while_one_of_the_four_is_still_healing():
    """Condition 1: all four consolidated validities 1. A signal healing after a flagged
    fault has no fault any more but is not valid: no split."""
    p = params()  # healing 10 s
    x = constant(60, (1.0, 1.0, 1.0, 1.0))
    x[30:] = SPLIT
    v = np.ones((60, 4), bool)
    v[5:10, 3] = False  # flagged from cycle 7 to 16, then healing
    tr = drive(p, x, v)
    assert tr.flagged[8, 3] and not tr.flagged[30:, 3].any()
    assert not tr.valid[30:, 3].any() and tr.valid[30:, :3].all()
    assert not tr.split_suspected.any() and not tr.split_confirmed.any()


@req("R-D-4", "R-2.3.2-1", "R-2.3.4-9")
def test_a_possibly_oscillating_signal_is_a_candidate_of_the_instantaneous_miscompare():
    """R-D-4: a possible oscillatory fault is no fault (2.3.4), so the signal is checked
    like every valid one, with its value of this cycle (2.3.2 compares "the value of each
    signal in the current execution cycle"): far from the vote it leaves that cycle's
    vote, and it stays valid; near it, it votes with its kept last value."""
    p = params(miscompare__instant_threshold=1.0)
    n = 400
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 1] += 1.6 * np.sin(14.0 * np.arange(n) / 100)
    tr = drive(p, x)
    poss = tr.osc_possible[:, 1]
    far = np.abs(x[:, 1] - np.r_[0.0, tr.voted[:-1]]) > 1.0
    assert (poss & far).sum() > 10 and (poss & ~far).sum() > 10
    assert (tr.inst[poss, 1] == far[poss]).all()
    assert tr.valid[poss].all() and (tr.used[poss, 1] == ~far[poss]).all()
    assert (tr.voted[poss] == 3.0).all()


@req("R-D-15", "R-D-11", "R-2.5-1")
def test_a_signal_without_a_value_is_not_used_while_its_flagged_fault_is_delayed():
    """docs/voter.md 9.2: a signal with no value is valid only while the consolidation
    persistence delays its flagged fault, and it is never used: outputs stay finite."""
    p = params(consolidation__persistence_s=0.05)  # 5 cycles
    x = constant(20, (3.0, 3.2, 2.9, 3.1))
    v = np.ones((20, 4), bool)
    v[:, 3] = False
    tr = drive(p, x, v)
    assert tr.flagged[:, 3].all() and tr.valid[:5, 3].all() and not tr.valid[6:, 3].any()
    assert not tr.used[:, 3].any()
    assert (tr.voted == 3.0).all() and (tr.faded == 3.0).all() and (tr.quality == 3).all()


@req("R-D-16", "R-D-10")
def test_the_first_vote_is_not_faded_however_late_and_with_one_signal():
    """The cycle where the voter is primed (first quality > 0) has faded = voted: there is
    no earlier output to fade from, also after cycles of quality 0 and with one signal."""
    p = params(consolidation__healing_s=0.05)
    x = constant(60, (3.0, 3.2, 2.9, 3.1))
    v = np.ones((60, 4), bool)
    v[:3] = False  # no signal for 3 cycles: flagged, then healing
    bank = VoterBank(p)
    tr = drive(p, x, v, bank=bank)
    k = int(np.argmax(tr.quality > 0))
    assert k > 3 and not tr.quality[:k].any() and (tr.faded[:k] == 0.0).all()
    assert (tr.quality[k:] == 4).all() and (tr.faded[k:] == tr.voted[k:]).all()
    assert tr.voted[k] == 3.05 and bank.state.primed.all()
    v = np.zeros((60, 4), bool)
    v[:, 0] = True
    bank = VoterBank(p)
    tr = drive(p, x, v, bank=bank)
    assert (tr.quality == 1).all() and (tr.voted == 3.0).all() and (tr.faded == 3.0).all()
    assert bank.state.primed.all()


@req("R-D-5", "R-2.3.2-6", "R-D-19")
def test_the_partner_failure_is_cleared_and_stays_cleared_with_three_valid():
    """R-D-5: the partner's failure lasts while either of the two has its own indication;
    once both cleared it is gone from the state, and a later miscompare of its former
    partner among three valid signals fails only that one (R-2.3.2-6 needs two valid)."""
    p = params(miscompare__instant_threshold=50.0, miscompare__filter_tau_s=0.2,
               consolidation__healing_s=0.0)  # fmt: skip
    n = 500
    v = np.ones((n, 4), bool)
    v[:, 2] = False
    v[:300, 3] = False  # signal 4 comes at 3 s
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[100:, 0] = 7.0  # vote 5.0: both 2.0 away, signal 1's filter ahead: it trips first
    tr = drive(p, x, v)
    k = int(np.argmax(tr.quality[100:] == 0)) + 100
    assert tr.miscompare[k, 0] and tr.miscompare[k, 1]
    frozen = tr.voted[k]
    x[k + 1 :, :2] = frozen  # both back on the frozen vote: their indications clear
    x[300:, 3] = frozen
    x[400:, 0] = frozen + 4.0  # then signal 1 alone miscompares, with three valid
    bank = VoterBank(p)
    first = drive(p, x[:400], v[:400], bank=bank)
    assert not first.miscompare[-100:].any() and first.valid[-50:, [0, 1, 3]].all()
    assert not bank.state.pair.any()
    tr = drive(p, x[400:], v[400:], bank=bank)
    assert tr.miscompare[-1, 0] and not tr.valid[-1, 0]
    assert not tr.miscompare[:, [1, 3]].any() and tr.valid[:, [1, 3]].all()
