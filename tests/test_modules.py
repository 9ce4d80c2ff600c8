"""Each module of the paper's section 2 on its own, through the bank's outputs.

Parameters are the paper's (config/params/paper.yaml, 100 Hz) unless a test says
otherwise; each test builds the smallest input that isolates one rule.
"""

from __future__ import annotations

import numpy as np
import pytest
from kit.voter import constant, drive, params

from gateway.voter import VoterBank
from gateway.voter.sort4 import NETWORK_MIN_LANES, sort4

BASE = (3.4, 3.2, 3.0, 2.9)


# -- 2.3.1 flagged faults ------------------------------------------------------------


@pytest.mark.req("R-2.3.1-1", "R-2.3.1-2")
def test_flagged_window_m_of_n():
    p = params()  # window 10, 8 ones needed
    n = 40
    v = np.ones((n, 4), bool)
    v[5:7, 0] = False  # two invalid in the window: still 8 of 10
    v[20:23, 1] = False  # three: 7 of 10 -> flagged at the third
    tr = drive(p, constant(n), v)
    assert not tr.flagged[:, 0].any()
    assert list(np.flatnonzero(tr.flagged[:, 1])) == list(range(22, 30))
    assert not tr.valid[22, 1]
    # flagged while the three zeros are in the window (cycles 22..29)


@pytest.mark.req("R-2.3.1-3")
def test_invalid_sample_is_discarded_and_previous_value_held():
    p = params()
    x = constant(6)
    x[2:4, 0] = 100.0  # garbage carried by a frame whose validity bit is 0
    v = np.ones((6, 4), bool)
    v[2:4, 0] = False
    tr = drive(p, x, v)
    assert np.allclose(tr.voted, 3.1)
    assert (tr.quality == 4).all()  # held value still voted, no flagged fault yet
    assert not tr.inst.any()


@pytest.mark.req("R-D-11")
def test_non_finite_sample_counts_as_invalid():
    p = params(flagged__window_cycles=3, flagged__min_valid_cycles=3)
    x = constant(5)
    x[2, 2] = np.nan
    x[3, 3] = np.inf
    tr = drive(p, x)
    assert tr.flagged[2, 2] and tr.flagged[3, 3]
    assert np.isfinite(tr.voted).all() and np.isfinite(tr.faded).all()


@pytest.mark.req("R-2.3.1-4", "R-D-8")
def test_reset_has_no_effect_on_flagged():
    p = params(consolidation__healing_s=0.0)
    v = np.ones((20, 4), bool)
    v[0:20, 3] = False
    r = np.zeros(20, bool)
    r[10] = True
    tr = drive(p, constant(20), v, r)
    assert tr.flagged[3:, 3].all()
    assert not tr.valid[10, 3], "Reset cannot make a flagged signal valid"


@pytest.mark.req("R-D-11")
def test_signal_without_any_value_is_flagged():
    p = params()
    v = np.ones((5, 4), bool)
    v[:, 0] = False
    tr = drive(p, constant(5), v)
    assert tr.flagged[:, 0].all()
    assert (tr.quality == 3).all()
    assert tr.voted[0] == pytest.approx(3.0)  # median of 3.2, 3.0, 2.9


# -- 2.3.3 range check ------------------------------------------------------------------


@pytest.mark.req("R-2.3.3-2", "R-2.3.3-3", "R-D-9", "R-D-12")
def test_out_of_range_held_at_once_declared_after_persistence():
    p = params(consolidation__healing_s=0.0)  # persistence 0.2 s = 20 cycles
    x = constant(60)
    x[10:40, 0] = 12.0
    tr = drive(p, x)
    assert (tr.voted[:10] == tr.voted[10]).all(), "the held value keeps voting"
    assert not tr.range[:30, 0].any()
    assert tr.range[30:40, 0].all(), "declared 20 cycles after the first out-of-range sample"
    assert not tr.valid[30, 0]
    assert not tr.range[40:, 0].any(), "cleared by the first in-range sample"
    assert tr.valid[40, 0]  # healing 0


@pytest.mark.req("R-2.3.3-1", "R-D-3")
def test_range_limits_inclusive():
    p = params()
    x = constant(40)
    x[:, 1] = 10.0
    x[:, 2] = -10.0
    tr = drive(p, x)
    assert not tr.range.any()


@pytest.mark.req("R-D-12")
def test_invalid_sample_leaves_range_counter():
    p = params(range__persistence_s=0.05)  # 5 cycles
    x = constant(20, (12.0, 3.2, 3.0, 2.9))
    v = np.ones((20, 4), bool)
    v[2:4, 0] = False
    tr = drive(p, x, v)
    # out-of-range cycles: 0, 1, 4, 5, 6, ... -> the 6th (count 6 > 5) is cycle 7
    assert list(np.flatnonzero(tr.range[:10, 0])) == [7, 8, 9]


@pytest.mark.req("R-2.3.3-5", "R-2.4-4")
def test_reset_clears_range_and_counter():
    p = params(consolidation__healing_s=0.0)
    x = constant(80)
    x[5:, 0] = 12.0  # declared at 25 (20 cycles after the first)
    r = np.zeros(80, bool)
    r[40] = True
    tr = drive(p, x, reset=r)
    assert tr.range[25:40, 0].all() and not tr.range[:25, 0].any()
    assert not tr.range[40:61, 0].any()
    assert tr.valid[40, 0], "Reset restores the validity in its cycle"
    assert tr.range[61, 0], "counting starts again after Reset: 20 cycles after 41"


# -- 2.3.2 miscompare -------------------------------------------------------------------


@pytest.mark.req("R-2.3.2-1", "R-2.3.2-2")
def test_instantaneous_threshold_is_strict_and_declares_nothing():
    p = params()
    x = constant(3, (3.4, 3.2, 3.0, 2.9))
    x[1, 0] = 3.1 + 2.0  # exactly the threshold away from voted(k-1) = 3.1
    x[2, 0] = 3.1 + 2.001
    tr = drive(p, x)
    assert not tr.inst[1, 0]
    assert tr.inst[2, 0]
    assert tr.valid[2].all() and tr.quality[2] == 3
    assert tr.voted[2] == pytest.approx(3.0)


@pytest.mark.req("R-2.3.2-5", "R-D-4")
def test_instantaneous_disabled_below_three_valid():
    p = params()
    v = np.ones((40, 4), bool)
    v[:, 2:] = False  # only signals 1 and 2 valid
    x = constant(40)
    x[20:, 0] = 9.0  # far from voted(k-1)
    tr = drive(p, x, v)
    assert not tr.inst.any()
    assert tr.voted[20] == pytest.approx(0.5 * 9.0 + 0.5 * 3.2)


@pytest.mark.req("R-2.3.2-3", "R-2.3.2-4", "R-D-1")
def test_persistent_filter_time_constant_and_hysteresis():
    # a constant error e: f(k) = e (1 - (1-a)^k); ON when f > 1.5, OFF when f < 1.0
    p = params(miscompare__instant_threshold=50.0, consolidation__healing_s=0.0)
    n = 2000
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:1000, 0] = 6.0  # error 3 against the median 3
    tr = drive(p, x)
    a = p.derived.miscompare_gain
    k_on = int(np.ceil(np.log(1 - 1.5 / 3.0) / np.log(1 - a)))
    t_on = np.flatnonzero(tr.miscompare[:, 0])[0]
    assert abs(t_on - k_on) <= 1
    assert tr.miscompare[t_on:1000, 0].all()
    off = np.flatnonzero(~tr.miscompare[1000:, 0])[0] + 1000
    # decays from about 3 to below 1.0: tau*ln(3) = 2.2 s, not at 1.5 (hysteresis)
    assert 1000 + 150 < off < 1000 + 260


@pytest.mark.req("R-2.3.2-6", "R-D-5")
def test_two_valid_signals_both_fail_and_partner_heals():
    p = params(consolidation__healing_s=0.5)
    n = 1800
    v = np.ones((n, 4), bool)
    v[:, 2:] = False
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[10:400, 0] = 8.0  # signal 1 diverges; only 1 and 2 valid
    x[400:, :2] = 5.5  # both back to the frozen voted value: the filters decay
    tr = drive(p, x, v)
    k = np.flatnonzero(tr.miscompare[:, 0] | tr.miscompare[:, 1])[0]
    assert tr.miscompare[k, 0] and tr.miscompare[k, 1], "both declared failed at once"
    assert not tr.valid[k, 0] and not tr.valid[k, 1]
    assert tr.quality[k] == 0
    # both heal once neither has its own indication, then after 0.5 s
    assert tr.valid[-1, :2].all()
    assert tr.quality[-1] == 2


@pytest.mark.req("R-2.3.2-7")
def test_filter_retained_while_flagged():
    """2.3.2: a flagged signal's filter keeps its value; it must not wind up on held data.

    Signal 1 jumps to 5.5 (2.5 from the vote) for one cycle, then its validity
    drops: the value held is 5.5. A filter still running would integrate the
    2.5 error and cross ON 1.5 after about tau ln 2.5 = 1.8 s; a retained one
    stays where that one cycle left it.
    """
    p = params(consolidation__healing_s=0.0, flagged__window_cycles=1, flagged__min_valid_cycles=1)
    n = 500
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[99, 0] = 5.5
    x[100:, 0] = 0.0  # garbage behind validity 0
    v = np.ones((n, 4), bool)
    v[100:450, 0] = False
    x[450:, 0] = 3.0
    bank = VoterBank(p)
    tr = drive(p, x[:101], v[:101], bank=bank)
    kept = bank.state.filt[0, 0]
    assert 0.0 < kept < 0.05
    tr = drive(p, x[101:450], v[101:450], bank=bank)
    assert tr.flagged[:, 0].all()
    assert bank.state.filt[0, 0] == kept, "retained while flagged"
    assert not tr.miscompare[:, 0].any()
    tr = drive(p, x[450:], v[450:], bank=bank)
    assert not tr.miscompare[:, 0].any() and tr.valid[:, 0].all()


@pytest.mark.req("R-2.3.2-7")
def test_filter_retained_while_out_of_range():
    """2.3.2: an out-of-range signal's filter keeps its value (held at 5.5, 2.5 from the vote)."""
    p = params(range__persistence_s=0.0, consolidation__healing_s=0.0)
    n = 600
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[99, 0] = 5.5  # last in-range value: the one held
    x[100:500, 0] = 50.0  # out of range: held at 5.5 and declared at once
    bank = VoterBank(p)
    drive(p, x[:100], bank=bank)
    kept = bank.state.filt[0, 0]
    assert 0.0 < kept < 0.05
    tr = drive(p, x[100:500], bank=bank)
    assert tr.range[:, 0].all()
    assert bank.state.filt[0, 0] == kept, "retained while out of range"
    assert not tr.miscompare[:, 0].any(), "no wind-up while out of range"
    tr = drive(p, x[500:], bank=bank)
    assert tr.valid[:, 0].all() and not tr.miscompare[:, 0].any()


@pytest.mark.req("R-2.3.2-9")
def test_filter_retained_while_split_confirmed():
    p = params(split__persistence_s=0.1, miscompare__instant_threshold=0.5)
    bank = VoterBank(p)
    x = constant(300, (2.0, 3.5, 3.0, 2.6))  # spread out, but no split: filters build up
    tr = drive(p, x[:100], bank=bank)
    before = bank.state.filt.copy()
    assert (before > 0.05).all() and not tr.miscompare.any()
    tr = drive(p, constant(200, (0.0, 0.1, 3.0, 3.1)), bank=bank)
    assert tr.split_suspected[:10].all() and tr.split_confirmed[10:].all()
    assert not tr.inst.any() and not tr.miscompare.any()
    assert (bank.state.filt == before).all(), "filters retained throughout the split"


@pytest.mark.req("R-2.3.2-10", "R-D-8")
def test_reset_zeroes_filters_and_clears_miscompare():
    p = params(consolidation__healing_s=100.0)
    n = 1200
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:600, 0] = 6.0
    r = np.zeros(n, bool)
    r[700] = True
    tr = drive(p, x, reset=r)
    assert tr.miscompare[600:700, 0].all()
    assert not tr.miscompare[700:, 0].any(), "filter zeroed: no indication after Reset"
    assert tr.valid[700:, 0].all(), "Reset restores the validity at once"
    assert not tr.inst[700].any()


@pytest.mark.req("R-2.3.2-10", "R-D-4")
def test_reset_priority_over_retention_clears_inst():
    p = params()
    x = constant(5)
    x[2:, 0] = 9.0
    r = np.array([0, 0, 0, 1, 0], bool)
    tr = drive(p, x, reset=r)
    assert tr.inst[2, 0]
    assert not tr.inst[3].any(), "Reset disables the instantaneous miscompare"
    assert tr.used[3, 0]


@pytest.mark.req("R-2.3.2-9")
def test_miscompare_disabled_while_split_suspected():
    p = params(split__persistence_s=5.0, miscompare__instant_threshold=0.5)
    x = constant(300, (0.0, 0.1, 3.0, 3.1))
    tr = drive(p, x)
    assert tr.split_suspected[1:].all()
    assert not tr.inst[1:].any()
    assert not tr.miscompare.any()


# -- 2.3.4 oscillatory faults -------------------------------------------------------------


def _sine(n, rate, amp, w, start=50):
    t = np.arange(n) / rate
    s = amp * np.sin(w * (t - start / rate))
    s[:start] = 0.0
    return s


@pytest.mark.req("R-2.3.4-4", "R-2.3.4-6", "R-2.3.4-9")
def test_in_band_oscillation_possible_then_confirmed_and_held():
    p = params(oscillation__confirm_s=0.5, consolidation__healing_s=0.0)
    n = 600
    # spread so that signal 2's value moves the median: (2.9, x, 3.0, 3.2)
    x = constant(n, (2.9, 3.1, 3.0, 3.2))
    x[:, 1] += _sine(n, 100, 1.5, 15.0)  # in the 4..49 rad/s band, above 1.0 after filtering
    tr = drive(p, x)
    k_poss = np.flatnonzero(tr.osc_possible[:, 1])[0]
    k_conf = np.flatnonzero(tr.osc[:, 1])[0]
    assert k_conf == k_poss + 50, "confirmed confirm_s after the possible fault"
    assert tr.osc_possible[k_poss:k_conf, 1].all()
    assert tr.valid[k_poss:k_conf, 1].all() and not tr.valid[k_conf, 1]
    # while possible, signal 2 votes with its last value before the indication:
    # the voted value is the median with that value, not with the sine
    last = x[k_poss - 1, 1]
    want = np.median([2.9, last, 3.0, 3.2])
    assert tr.used[k_poss:k_conf, 1].all() and (tr.quality[k_poss:k_conf] == 4).all()
    assert np.allclose(tr.voted[k_poss:k_conf], want, rtol=0, atol=1e-12)
    free = [np.median([2.9, v, 3.0, 3.2]) for v in x[k_poss:k_conf, 1]]
    assert np.ptp(free) > 0.05, "the sine itself would move the median"
    assert not tr.osc[:, [0, 2, 3]].any()


@pytest.mark.req("R-2.3.4-7")
def test_oscillation_of_the_variable_is_not_a_fault():
    p = params(oscillation__confirm_s=1.0)
    n = 800
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    for i, lag in enumerate((0, 10, 20, 30)):  # the others start a bit later
        x[:, i] += _sine(n, 100, 1.5, 15.0, start=50 + lag)
    tr = drive(p, x)
    assert not tr.osc.any(), "all four oscillate: the variable itself oscillates"
    assert tr.osc_possible[:, 0].any(), "the first one is suspected..."
    assert not tr.osc_possible[-100:].any(), "...and withdrawn when the others oscillate"


@pytest.mark.req("R-2.3.4-2")
@pytest.mark.parametrize("w", [1.0, 150.0])
def test_out_of_band_oscillation_ignored(w):
    p = params(miscompare__instant_threshold=50.0, miscompare__persistent_on=40.0,
               miscompare__persistent_off=30.0)  # fmt: skip
    n = 800
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 1] += _sine(n, 100, 2.0, w)
    tr = drive(p, x)
    assert not tr.osc_possible.any() and not tr.osc.any()


@pytest.mark.req("R-2.3.4-5")
def test_two_valid_one_oscillating_is_not_a_fault():
    p = params()
    n = 600
    v = np.ones((n, 4), bool)
    v[:, 2:] = False
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 1] += _sine(n, 100, 1.5, 15.0)
    tr = drive(p, x, v)
    assert not tr.osc_possible.any() and not tr.osc.any()


@pytest.mark.req("R-2.3.4-8", "R-D-14")
def test_oscillatory_fault_cleared_when_it_stops_and_by_reset():
    p = params(oscillation__confirm_s=0.2, consolidation__healing_s=0.0)
    n = 1200
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 1] += _sine(n, 100, 1.5, 15.0)
    x[700:, 1] = 3.0  # stops at 7 s
    r = np.zeros(n, bool)
    r[400] = True
    tr = drive(p, x, reset=r)
    assert tr.osc[399, 1]
    assert not tr.osc[400, 1] and not tr.osc_possible[400, 1], "Reset clears it"
    assert tr.osc[450:700, 1].any(), "still oscillating: detected again"
    assert not tr.osc[-1, 1] and tr.valid[-1, 1], "cleared once it stops"


# -- 2.3.5 split ------------------------------------------------------------------------


@pytest.mark.req("R-2.3.5-1", "R-2.3.5-3", "R-2.3.5-4", "R-2.3.5-5", "R-2.4-3", "R-D-6")
def test_split_suspected_holds_then_confirmed_fails_all_until_reset():
    p = params()  # small 0.2, large 2.0, persistence 0.5 s
    n = 400
    x = constant(n, (3.0, 3.05, 3.1, 3.0))
    x[50:, :] = (0.0, 0.1, 3.0, 3.1)  # two pairs 3 apart
    x[200:, :] = (3.0, 3.0, 3.0, 3.0)  # they agree again: still never healed
    r = np.zeros(n, bool)
    r[300] = True
    tr = drive(p, x, reset=r)
    assert not tr.split_suspected[:50].any()
    assert tr.split_suspected[50:100].all()
    assert (tr.voted[50:100] == tr.voted[49]).all(), "voted value held while suspected"
    assert (tr.quality[50:100] == 0).all()
    assert tr.split_confirmed[100:300].all()
    assert not tr.valid[100:300].any() and (tr.quality[100:300] == 0).all()
    assert not tr.split_confirmed[300:].any() and tr.valid[300:].all()


@pytest.mark.req("R-2.3.5-4", "R-2.3.5-5", "R-D-13")
def test_reset_during_a_standing_split_never_votes_the_mid_gap_value():
    """Issue 13's reproduction: a Reset while the two pairs still disagree.

    Signals 3.0, 3.05, 3.1, 3.15; from 1 s signals 3 and 4 jump to 6.1, 6.15;
    a one-cycle Reset at 3.00 s. The median of the pairs, 4.575, is "incorrect
    regardless of which pair has the correct value" (2.3.5): it is never voted.
    """
    p = params()  # split persistence 0.5 s = 50 cycles
    n = 500
    x = constant(n, (3.0, 3.05, 3.1, 3.15))
    x[100:, 2:] = (6.1, 6.15)
    r = np.zeros(n, bool)
    r[300] = True
    tr = drive(p, x, reset=r)
    held = 0.5 * 3.05 + 0.5 * 3.1
    assert tr.voted[99] == held and tr.quality[99] == 4
    assert tr.split_suspected[100:150].all() and tr.split_confirmed[150:300].all()
    # the Reset cycle: validities restored, the split suspected again at once
    assert tr.valid[300].all(), "Reset restores every validity"
    assert tr.split_suspected[300] and not tr.split_confirmed[300]
    assert tr.quality[300] == 0 and tr.voted[300] == held and tr.faded[300] == held
    assert tr.split_suspected[300:350].all() and tr.split_confirmed[350:].all()
    assert (tr.voted[100:] == held).all()
    assert np.allclose(tr.faded[100:], held, rtol=0, atol=1e-12)  # Eq. (1) between equal values
    assert (tr.quality[100:] == 0).all()
    mid_gap = 0.5 * 3.1 + 0.5 * 6.1
    assert not np.isclose(tr.voted, mid_gap).any()


@pytest.mark.req("R-2.3.5-5", "R-2.4-4", "R-D-13")
def test_reset_during_a_split_with_zero_persistence_confirms_again_after_it():
    """2.3.5: Reset removes "the 2 by 2 split fault indication", with no exception for a
    persistence of 0: in the one Reset cycle the split is only suspected and all four
    are valid; it is confirmed again in the next cycle, the voted value held throughout."""
    p = params(split__persistence_s=0.0)
    x = constant(40, (3.0, 3.05, 3.1, 3.15))
    x[10:, 2:] = (6.1, 6.15)
    r = np.zeros(40, bool)
    r[20] = True
    tr = drive(p, x, reset=r)
    assert tr.split_confirmed[10:20].all() and tr.split_confirmed[21:].all()
    assert not tr.split_confirmed[20] and tr.split_suspected[20]
    assert not tr.split_suspected[:20].any() and not tr.split_suspected[21:].any()
    assert tr.valid[20].all() and not tr.valid[21:].any() and tr.quality[20] == 0
    assert (tr.voted[10:] == tr.voted[9]).all()


@pytest.mark.req("R-2.3.5-2", "R-D-13")
def test_split_sees_an_oscillatory_fault_of_the_same_cycle():
    """2.3.5: the four must be valid considering oscillatory faults: no suspicion in the
    cycle an oscillatory fault is confirmed (not one cycle later)."""
    p = params(oscillation__amplitude_threshold=0.05, oscillation__confirm_s=0.5,
               split__small_threshold=0.3, split__persistence_s=5.0)  # fmt: skip
    n = 400
    x = constant(n, (0.0, 0.05, 0.02, 0.04))
    t = np.arange(n) / 100
    x[100:, 2:] = (3.0, 3.05)  # the pairs split at 1 s ...
    x[100:, 0] += 0.1 * np.sin(15.0 * (t[100:] - 1.0))  # ... while signal 1 oscillates
    tr = drive(p, x)
    k = np.flatnonzero(tr.osc[:, 0])[0]
    assert tr.split_suspected[100:k].all(), "a possible oscillation is no fault yet"
    assert tr.osc_possible[k - 1, 0] and not tr.valid[k, 0]
    assert not tr.split_suspected[k:].any() and not tr.split_confirmed.any()


@pytest.mark.req("R-2.3.5-2", "R-D-13", "R-D-15")
def test_split_sees_a_miscompare_fault_not_yet_consolidated():
    """With a consolidation persistence, a signal can carry a persistent miscompare fault
    while still valid: 2.3.5 asks for no such fault on any of the four."""
    p = params(consolidation__persistence_s=2.0, miscompare__filter_tau_s=0.1,
               miscompare__instant_threshold=50.0)  # fmt: skip
    n = 300
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:100, 0] = 6.0  # signal 1 miscompares: fault after ~0.07 s, validity drops after 2 s
    x[100:, :] = (6.0, 6.05, 3.0, 3.05)  # the scenario of a split, signal 1 still faulty
    tr = drive(p, x)
    k_mis = np.flatnonzero(tr.miscompare[:, 0])[0]
    assert k_mis < 100 and tr.miscompare[k_mis:200, 0].all()
    assert tr.valid[100:200, 0].all(), "its validity has not dropped yet"
    assert not tr.split_suspected[100:200].any() and not tr.split_confirmed[:200].any()


@pytest.mark.req("R-2.3.5-2")
def test_no_split_when_a_signal_is_invalid():
    p = params()
    x = constant(200, (0.0, 0.1, 3.0, 3.1))
    v = np.ones((200, 4), bool)
    v[:, 3] = False
    tr = drive(p, x, v)
    assert not tr.split_suspected.any() and not tr.split_confirmed.any()


@pytest.mark.req("R-2.3.5-1")
def test_no_split_when_pairs_are_not_tight():
    p = params()
    x = constant(200, (0.0, 0.5, 3.0, 3.1))  # 0.5 apart > small threshold 0.2
    tr = drive(p, x)
    assert not tr.split_suspected.any()


# -- 2.4 consolidation ------------------------------------------------------------------


@pytest.mark.req("R-2.4-2", "R-D-9")
def test_healing_time_exact():
    p = params(consolidation__healing_s=0.3, range__persistence_s=0.0)
    x = constant(100)
    x[10:20, 0] = 12.0
    tr = drive(p, x)
    assert not tr.valid[10:50, 0].any()
    assert tr.valid[50:, 0].all(), "valid 30 cycles after the fault went away at cycle 20"


@pytest.mark.req("R-D-15")
def test_consolidation_persistence_delays_the_drop():
    p = params(consolidation__persistence_s=0.05, range__persistence_s=0.0)
    x = constant(30)
    x[10:12, 0] = 12.0  # a 2-cycle fault: shorter than the 5-cycle persistence
    x[20:30, 0] = 12.0
    tr = drive(p, x)
    assert tr.range[10:12, 0].all() and tr.valid[10:20, 0].all()
    assert tr.valid[20:25, 0].all() and not tr.valid[25:, 0].any()


# -- 2.5 vote -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("valid", "expected"),
    [
        ((1, 1, 1, 1), 0.5 * 3.0 + 0.5 * 3.2),
        ((0, 1, 1, 1), 3.0),
        ((0, 1, 0, 1), 0.5 * 3.2 + 0.5 * 2.9),
        ((0, 0, 0, 1), 2.9),
    ],
)
@pytest.mark.req("R-2.5-1", "R-2.5-3", "R-2.5-4")
def test_median_of_valid_signals(valid, expected):
    p = params()
    v = np.tile(np.array(valid, bool), (30, 1))
    tr = drive(p, constant(30), v)
    assert tr.voted[-1] == expected
    assert tr.quality[-1] == sum(valid)


@pytest.mark.req("R-2.5-2")
def test_frozen_when_no_signal():
    p = params()
    v = np.ones((40, 4), bool)
    v[10:, :] = False
    tr = drive(p, constant(40), v)
    assert (tr.quality[13:] == 0).all()
    assert (tr.voted[13:] == tr.voted[12]).all()


@pytest.mark.req("R-2.5-1", "R-2.3.5-1")
@pytest.mark.parametrize("lanes", [9, NETWORK_MIN_LANES * 3])
def test_sort4_matches_sort(lanes):
    """All four rows sorted, below the network's lane count (np.sort) and from it on."""
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, lanes))
    a[:, :5] = np.inf
    a[1, 7] = a[2, 7]
    got = np.stack(sort4(a))
    assert (got == np.sort(a, axis=0)).all()


# -- 2.6 fading -------------------------------------------------------------------------


@pytest.mark.req("R-2.6-2", "R-2.6-3", "R-D-16")
def test_fading_eq1_and_restart():
    p = params(consolidation__healing_s=0.0, fading__transition_s=0.1)  # 10 cycles
    n = 60
    x = constant(n)
    v = np.ones((n, 4), bool)
    v[10:, 0] = False  # the third zero (cycle 12) flags signal 1: the used set changes
    tr = drive(p, x, v)
    k_e = 12
    assert tr.voted[k_e] == pytest.approx(3.0)
    w_e = tr.faded[k_e - 1]
    for j in range(0, 10):
        r = j * (0.01 / 0.1)
        assert tr.faded[k_e + j] == tr.voted[k_e + j] * r + w_e * (1 - r)
    assert (tr.faded[k_e + 10 :] == tr.voted[k_e + 10 :]).all()


@pytest.mark.req("R-2.6-4", "R-D-16")
def test_fading_restarts_on_a_change_mid_transition():
    p = params(consolidation__healing_s=0.0, fading__transition_s=0.2)
    n = 80
    v = np.ones((n, 4), bool)
    v[10:, 0] = False  # change at 12
    v[15:, 3] = False  # change at 17, mid-transition
    tr = drive(p, constant(n), v)
    w = tr.faded[16]
    r = 1 * (0.01 / 0.2)
    assert tr.faded[17] == w
    assert tr.faded[18] == tr.voted[18] * r + w * (1 - r)


@pytest.mark.req("R-2.6-5", "R-D-16")
def test_reset_makes_faded_equal_voted():
    p = params(consolidation__healing_s=0.0, fading__transition_s=1.0)
    v = np.ones((30, 4), bool)
    v[10:, 0] = False
    r = np.zeros(30, bool)
    r[16] = True
    tr = drive(p, constant(30), v, r)
    assert tr.faded[15] != tr.voted[15]
    assert tr.faded[16] == tr.voted[16]


# -- the bank --------------------------------------------------------------------------------


@pytest.mark.req("R-2.2-1")
def test_lanes_are_independent_and_params_per_lane():
    p1, p2 = params(), params(range__upper=3.3)
    bank = VoterBank([p1, p2])
    x = np.tile(np.array(BASE), (2, 1))
    for _ in range(30):
        out = bank.step(x, np.ones((2, 4), bool), np.zeros(2, bool))
    assert out.valid[0].all()
    assert not out.valid[1, 0], "3.4 is out of range in lane 2 only"


@pytest.mark.req("R-2.5-1", "R-2.5-2", "R-2.5-3", "R-2.5-4")
@pytest.mark.parametrize("lanes", [5, NETWORK_MIN_LANES + 8])
def test_many_lanes_vote_as_each_lane_alone(lanes):
    """The numpy paths for more lanes (a median per lane; the sorting network from
    NETWORK_MIN_LANES on) vote exactly what a one-lane bank votes, for every count
    of used signals 0..4 and ties."""
    p = params(range__persistence_s=0.0, consolidation__healing_s=0.0)
    rng = np.random.default_rng(lanes)
    n = 60
    x = np.round(3.0 + rng.normal(0, 0.3, (n, lanes, 4)), 1)  # rounded: ties happen
    v = rng.random((n, lanes, 4)) < 0.7
    v[:3] = True
    x[:, ::7, 2] = 10.5  # some lanes with a signal out of range
    r = np.zeros((n, lanes), bool)
    r[30, ::5] = True
    bank = VoterBank(p, lanes=lanes)
    outs = bank.run(x, v, r)
    assert {int(q) for o in outs for q in o.quality} == {0, 1, 2, 3, 4}
    for b in range(lanes):
        alone = VoterBank(p).run(x[:, b], v[:, b], r[:, b])
        for k, (o, a) in enumerate(zip(outs, alone, strict=True)):
            for name in o.__dataclass_fields__:
                assert (getattr(o, name)[b] == getattr(a, name)[0]).all(), (b, k, name)


def test_state_round_trip_continues_identically():
    p = params()
    x = constant(500)
    x[100:, 1] = np.linspace(3.2, 9.0, 400)
    a, b = VoterBank(p), VoterBank(p)
    ones, zero = np.ones((1, 4), bool), np.zeros(1, bool)
    for k in range(250):
        a.step(x[k : k + 1], ones, zero)
    b.state = a.state
    for k in range(250, 500):
        oa, ob = a.step(x[k : k + 1], ones, zero), b.step(x[k : k + 1], ones, zero)
        for name in oa.__dataclass_fields__:
            assert (getattr(oa, name) == getattr(ob, name)).all(), (k, name)


def test_state_take_and_join():
    p = params()
    bank = VoterBank(p, lanes=3)
    x = np.array([BASE, (0, 0, 0, 0), (1, 2, 3, 4)], float)
    for _ in range(20):
        bank.step(x, np.ones((3, 4), bool), np.zeros(3, bool))
    st = bank.state
    joined = st.join([st.take([2]), st.take([0, 1])])
    other = VoterBank(p, lanes=3)
    other.state = joined
    o = other.step(x[[2, 0, 1]], np.ones((3, 4), bool), np.zeros(3, bool))
    ref = bank.step(x, np.ones((3, 4), bool), np.zeros(3, bool))
    assert (o.voted == ref.voted[[2, 0, 1]]).all()


def test_state_into_bank_with_other_window_length():
    bank = VoterBank(params())
    v = np.ones((1, 4), bool)
    v[0, 0] = False
    for _ in range(3):
        bank.step(np.array([BASE]), v, np.zeros(1, bool))
    wider = VoterBank(params(flagged__window_cycles=20, flagged__min_valid_cycles=18))
    wider.state = bank.state
    out = wider.step(np.array([BASE]), np.ones((1, 4), bool), np.zeros(1, bool))
    assert out.flagged[0, 0], "the 3 zeros are remembered: 17 ones of 20 < 18"
    fresh = VoterBank(params(flagged__window_cycles=20, flagged__min_valid_cycles=18))
    assert not fresh.step(np.array([BASE]), np.ones((1, 4), bool), np.zeros(1, bool)).flagged.any()


def test_bad_construction():
    with pytest.raises(ValueError):
        VoterBank([])
    with pytest.raises(ValueError):
        VoterBank([params()], lanes=2)
    with pytest.raises(TypeError):
        VoterBank(["x"])  # type: ignore[list-item]
