"""Requirement-traced tests written from the paper's sentences themselves.

Each test reads one requirement of docs/requirements.md (quoted in its marker's
id) and checks what the sentence says, at the level the sentence says it: not
the cycle-exact rules of docs/voter.md, which the oracle transcribes and the
bank shares. So a misreading of the paper that the bank and the oracle share
does not pass here. Where a sentence can be checked against an independent
computation (a sliding count, a median, a first-order response), the test
computes it directly.

Parameters are the paper's section 4 values (config/params/paper.yaml, 100 Hz) unless
a test says otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from kit.voter import Trace, constant, drive, mapping, params

from gateway.errors import ParamsError
from gateway.files.paramfile import params_from_mapping
from gateway.voter import VoterBank, VoterOutput
from gateway.voter.oscillation import BandPass, count_half_cycles
from gateway.voter.window import SlidingCount

req = pytest.mark.req
SPREAD = (2.9, 3.0, 3.2, 3.4)  # four healthy signals whose median moves with each of them


def _run(p, x, v=None, reset=None):
    return drive(p, x, v, reset)


# -- 2 and 2.1: inputs, outputs, healthy signals only ------------------------------------


@req("R-2.1-1", "R-2.1-2")
def test_inputs_and_outputs_are_those_of_tables_1_and_2():
    bank = VoterBank(params(), lanes=3)
    out = bank.step(np.tile(SPREAD, (3, 1)), np.ones((3, 4), bool), np.zeros(3, bool))
    assert isinstance(out, VoterOutput)
    assert out.faded.shape == (3,) and out.faded.dtype.kind == "f"
    assert out.quality.shape == (3,) and out.quality.dtype.kind == "i"
    assert ((out.quality >= 0) & (out.quality <= 4)).all()
    assert out.valid.shape == (3, 4) and out.valid.dtype == bool
    with pytest.raises(ValueError):  # validity and Reset are Boolean numbers, nothing else
        bank.step(np.tile(SPREAD, (3, 1)), np.full((3, 4), 0.5), np.zeros(3, bool))


@req("R-2-1", "R-2.5-1")
def test_voted_value_from_healthy_signals_only():
    """A signal with a fault, or out of this cycle's vote, never moves the voted value."""
    p = params(range__persistence_s=0.0, consolidation__healing_s=0.0)
    x = constant(40, SPREAD)
    x[10:20, 3] = 10.5  # out of range: held, then declared
    x[25, 2] = 3.2 + 2.5  # a one-cycle peak: instantaneous miscompare
    tr = _run(p, x)
    assert tr.voted[15] == np.median([2.9, 3.0, 3.2])
    assert tr.quality[15] == 3
    assert tr.voted[25] == np.median([2.9, 3.0, 3.4]) and tr.quality[25] == 3
    for k in (5, 30, 39):
        assert tr.voted[k] == np.median(SPREAD) and tr.quality[k] == 4


# -- 2.2 parameters -------------------------------------------------------------------------

#: Table 3, row by row, as the parameter file names it
TABLE_3 = [
    "rate_hz",
    "flagged.window_cycles",
    "flagged.min_valid_cycles",
    "range.lower",
    "range.upper",
    "range.persistence_s",
    "miscompare.instant_threshold",
    "miscompare.persistent_on",
    "miscompare.persistent_off",
    "miscompare.filter_tau_s",
    "oscillation.band_low_rad_s",
    "oscillation.band_high_rad_s",
    "oscillation.amplitude_threshold",
    "oscillation.window_s",
    "split.persistence_s",
    "split.small_threshold",
    "split.large_threshold",
    "consolidation.persistence_s",
    "consolidation.healing_s",
    "fading.transition_s",
]


@req("R-2.2-1")
@pytest.mark.parametrize("key", TABLE_3)
def test_every_table_3_parameter_is_configurable_and_required(key):
    m = mapping()
    node = m
    *path, last = key.split(".")
    for part in path:
        node = node[part]
    del node[last]
    with pytest.raises(ParamsError, match=rf"{key}: missing key"):
        params_from_mapping(m)


# -- 2.3.1 flagged faults --------------------------------------------------------------------


@req("R-2.3.1-1", "R-2.3.1-2")
@pytest.mark.parametrize(("window", "need"), [(5, 3), (10, 8), (1, 1), (4, 4)])
def test_flagged_is_fewer_than_m_ones_among_the_last_n(window, need):
    """The window's output is 1 when at least M of the last N input validities are 1."""
    p = params(flagged__window_cycles=window, flagged__min_valid_cycles=need)
    rng = np.random.default_rng(window * 100 + need)
    n = 300
    v = rng.random((n, 4)) < 0.8
    v[:, 0] = True  # one signal always valid keeps the voter voting
    v[0] = True  # every signal has a value to hold (a signal that never had one: R-D-11)
    tr = _run(p, constant(n, SPREAD), v)
    padded = np.vstack([np.ones((window - 1, 4), bool), v])  # the window starts full of ones
    ones = np.array([padded[k : k + window].sum(axis=0) for k in range(n)])
    assert (tr.flagged == (ones < need)).all()


@req("R-2.3.1-3")
def test_sample_with_validity_0_is_discarded_and_the_previous_one_held():
    p = params()
    x = constant(10, SPREAD)
    x[4:6, 1] = 100.0  # garbage behind validity 0 (two cycles: not flagged yet)
    v = np.ones((10, 4), bool)
    v[4:6, 1] = False
    tr = _run(p, x, v)
    # signal 2 still votes, with its previous value 3.0: the median does not move
    assert (tr.voted == np.median(SPREAD)).all() and (tr.quality == 4).all()


@req("R-2.3.1-4")
def test_reset_has_no_effect_on_the_flagged_faults():
    p = params(flagged__window_cycles=6, flagged__min_valid_cycles=4)
    rng = np.random.default_rng(7)
    n = 200
    v = rng.random((n, 4)) < 0.6
    r = rng.random(n) < 0.1
    with_reset = _run(p, constant(n, SPREAD), v, r)
    without = _run(p, constant(n, SPREAD), v)
    assert (with_reset.flagged == without.flagged).all()


# -- 2.3.2 miscompare --------------------------------------------------------------------------


@req("R-2.3.2-1")
def test_comparison_is_with_the_previous_voted_value():
    """All four step by 2.5 at once: each is 2.5 from the previous vote (not from this one)."""
    p = params()
    x = constant(20, SPREAD)
    x[10:] += 2.5
    tr = _run(p, x)
    assert tr.inst[10].all(), "every signal is more than 2 from voted(k-1)"
    assert tr.quality[10] == 0 and tr.voted[10] == tr.voted[9]


@req("R-2.3.2-2")
def test_instantaneous_miscompare_removes_the_signal_for_that_cycle_only():
    p = params()
    x = constant(20, SPREAD)
    x[10, 3] = np.median(SPREAD) + 2.01  # just beyond the threshold, for one cycle
    x[12, 3] = np.median(SPREAD) + 1.99  # just inside it
    tr = _run(p, x)
    assert tr.inst[10, 3] and not tr.used[10, 3] and tr.quality[10] == 3
    assert tr.voted[10] == np.median([2.9, 3.0, 3.2])
    assert tr.valid[10].all(), "no fault is declared"
    assert not tr.inst[11].any() and tr.quality[11] == 4
    assert not tr.inst[12].any() and tr.used[12, 3]
    assert not tr.miscompare.any()


def _filter_response(e: float, tau: float, ts: float, n: int) -> np.ndarray:
    """A first-order low-pass fed the constant e from 0: e (1 - exp(-t / tau))."""
    return e * (1 - np.exp(-np.arange(1, n + 1) * ts / tau))


@req("R-2.3.2-3", "R-D-1")
@pytest.mark.parametrize("error", [1.6, 2.5, 4.0])
def test_persistent_fault_when_the_filtered_difference_exceeds_on(error):
    p = params(miscompare__instant_threshold=50.0)
    n = 1500
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 0] = 3.0 + error  # the median stays 3.0: the difference is `error` every cycle
    tr = _run(p, x)
    f = _filter_response(error, 2.0, 0.01, n)
    k_on = int(np.argmax(f > 1.5))  # the first cycle the filtered value is above ON
    k = int(np.argmax(tr.miscompare[:, 0]))
    assert tr.miscompare[k:, 0].all()
    # the first vote primes the filter one cycle late; allow that cycle
    assert k_on <= k <= k_on + 1


@req("R-2.3.2-3")
def test_no_persistent_fault_below_on():
    p = params(miscompare__instant_threshold=50.0)
    x = constant(3000, (3.0, 3.0, 3.0, 3.0))
    x[:, 0] = 4.45  # a difference of 1.45: the filtered value tends to 1.45 < ON
    tr = _run(p, x)
    assert not tr.miscompare.any() and tr.valid.all()


@req("R-2.3.2-4")
def test_hysteresis_between_off_and_on():
    p = params(miscompare__instant_threshold=50.0, consolidation__healing_s=0.0)
    n = 4000
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:1000, 0] = 6.0  # declared
    x[1000:3000, 0] = 4.2  # 1.2: between OFF and ON, for 20 s: stays declared
    x[3000:, 0] = 3.5  # 0.5: below OFF: removed
    tr = _run(p, x)
    assert tr.miscompare[800:3000, 0].all(), "not removed while between the thresholds"
    assert not tr.miscompare[-1, 0]
    # a filter that starts at 4.2's level and decays towards 0.5 gets below OFF
    k_off = 3000 + int(np.argmax(~tr.miscompare[3000:, 0]))
    assert k_off < 3000 + 400


@req("R-2.3.2-5")
@pytest.mark.parametrize("n_valid", [2, 1])
def test_no_instantaneous_miscompare_with_two_or_fewer_valid(n_valid):
    p = params()
    n = 50
    v = np.zeros((n, 4), bool)
    v[:, :n_valid] = True
    x = constant(n, SPREAD)
    x[20:, 0] = 9.0
    tr = _run(p, x, v)
    assert not tr.inst.any()
    assert tr.used[20, 0], "the divergent signal stays in the vote"


@req("R-2.3.2-2", "R-2.3.2-5", "R-2.3.4-6", "R-D-4")
def test_possible_oscillation_counts_as_valid_for_the_instantaneous_miscompare():
    """2.3.2: the instantaneous miscompare "is disabled when there are only two or less
    valid signals", and "the divergent signal is removed from the voted value
    calculation in that execution cycle". 2.3.4: before the confirmation "this time
    frame works as a persistence to declare an oscillatory fault": a possible
    oscillatory fault is no fault yet, so its signal is one of three valid signals.

    Signal 4 invalid, signal 3 possibly oscillating, a spike on signal 2: the spike
    leaves the vote (quality 2) and the voted value stays where it was.
    """
    p = params(oscillation__confirm_s=0.8)
    n = 300
    v = np.ones((n, 4), bool)
    v[:, 3] = False
    x = constant(n, (3.0, 0.0, 3.2, 3.3))
    x[:, 2] += 1.5 * np.sin(14.0 * np.arange(n) / 100)
    k0 = int(np.argmax(_run(p, x, v).osc_possible[:, 2]))  # signal 3's own detector
    kept = x[k0 - 1, 2]  # the last value kept for the vote (2.3.4)
    assert kept > 3.0
    x[:, 1] = 0.5 * 3.0 + 0.5 * kept  # between signal 1 and signal 3's kept value
    k = k0 + 20
    x[k, 1] += 2.5  # the spike
    tr = _run(p, x, v)
    assert tr.osc_possible[k0 : k + 1, 2].all() and not tr.osc[: k + 1].any()
    assert tr.valid[k, :3].all() and not tr.valid[k, 3]
    assert tr.inst[k, 1] and not tr.inst[k, [0, 2]].any()
    assert tr.quality[k] == 2 and not tr.used[k, 1]
    assert tr.voted[k] == tr.voted[k - 1] == x[0, 1], "the spike never reaches the vote"


@req("R-2.3.2-6")
def test_two_valid_one_miscompare_fails_both():
    p = params(miscompare__filter_tau_s=0.2)
    n = 400
    v = np.ones((n, 4), bool)
    v[:, 2:] = False
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[50:, 0] = 6.0  # |6 - 4.5| = |3 - 4.5| = 1.5: both filters run towards 1.5 ...
    x[50:, 1] = 2.9  # ... and signal 2's a little further: it trips first
    tr = _run(p, x, v)
    k = int(np.argmax(~tr.valid[:, 0] | ~tr.valid[:, 1]))
    assert k > 50
    assert not tr.valid[k, 0] and not tr.valid[k, 1], "both in the same cycle"
    assert tr.quality[k] == 0


@req("R-2.3.2-7")
def test_no_filter_history_from_known_invalid_samples():
    """A signal flagged for a long time comes back with the filter it had, not a wound-up one."""
    p = params(flagged__window_cycles=1, flagged__min_valid_cycles=1, consolidation__healing_s=0.0)
    n = 1200
    x = constant(n, SPREAD)
    x[99, 3] = 5.9  # 2.8 from the vote: the value that will be held
    x[100:1100, 3] = -50.0
    v = np.ones((n, 4), bool)
    v[100:1100, 3] = False
    x[1100:, 3] = 3.4
    tr = _run(p, x, v)
    assert not tr.miscompare[:, 3].any()
    assert tr.valid[1100:, 3].all() and (tr.quality[1100:] == 4).all()


@req("R-2.3.2-8")
def test_two_valid_then_one_flagged_does_not_discard_the_other():
    p = params(flagged__window_cycles=1, flagged__min_valid_cycles=1)
    n = 600
    v = np.ones((n, 4), bool)
    v[:, 2:] = False
    v[100:, 0] = False  # signal 1 becomes invalid: flagged
    x = constant(n, (3.0, 3.2, 3.0, 3.0))
    x[100:, 0] = 40.0  # whatever it carries behind validity 0
    tr = _run(p, x, v)
    assert tr.flagged[100:, 0].all()
    assert tr.valid[:, 1].all() and not tr.miscompare[:, 1].any()
    assert (tr.quality[101:] == 1).all() and (tr.voted[101:] == 3.2).all()


@req("R-2.3.2-9")
def test_split_suspected_retains_filters_and_disables_instantaneous():
    p = params(split__persistence_s=10.0, miscompare__filter_tau_s=0.1)
    n = 400
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[100:] = (0.0, 0.1, 3.0, 3.1)  # the low pair is 3 from the previous vote
    bank = VoterBank(p)
    drive(p, x[:100], bank=bank)
    before = bank.state.filt.copy()
    tr = drive(p, x[100:], bank=bank)
    assert tr.split_suspected.all()
    assert not tr.inst.any(), "a pair 3 away from the vote is not instantaneous-miscompared"
    assert not tr.miscompare.any() and tr.valid.all()
    assert (bank.state.filt == before).all()


@req("R-2.3.2-10")
def test_reset_nulls_the_filter_and_removes_both_miscompares():
    p = params(consolidation__healing_s=100.0)
    n = 1000
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:600, 0] = 6.0  # persistent fault
    x[600:, 0] = 5.5  # and instantaneous in the Reset cycle (2.5 from the vote)
    r = np.zeros(n, bool)
    r[700] = True
    bank = VoterBank(p)
    tr = drive(p, x[:700], bank=bank)
    assert tr.miscompare[-1, 0]
    tr = drive(p, x[700:701], reset=[True], bank=bank)
    assert (bank.state.filt[0] == 0.0).all(), "the filter output becomes null"
    assert not tr.miscompare[0].any() and not tr.inst[0].any()
    assert tr.valid[0].all()


# -- 2.3.3 range --------------------------------------------------------------------------------


@req("R-2.3.3-1", "R-2.3.3-2", "R-2.3.3-3")
@pytest.mark.parametrize(("lower", "upper", "value"), [(-10.0, 10.0, 10.5), (2.0, 5.0, 1.9)])
def test_out_of_range_held_at_once_and_declared_after_the_persistence(lower, upper, value):
    p = params(range__lower=lower, range__upper=upper, range__persistence_s=0.3)
    n = 100
    x = constant(n, SPREAD)
    x[20:, 2] = value
    tr = _run(p, x)
    # "immediately perceived ... kept in its previous value": the median never moves
    assert (tr.voted[:50] == np.median(SPREAD)).all() and (tr.quality[:50] == 4).all()
    assert not tr.range[:45].any()  # 0.3 s after 0.2 s, with a cycle to spare
    assert tr.range[60:, 2].all() and not tr.valid[60:, 2].any()
    assert not tr.range[:, [0, 1, 3]].any()


@req("R-2.3.3-4")
def test_range_check_invalidates_only_the_out_of_range_one_of_two():
    p = params()
    n = 300
    v = np.ones((n, 4), bool)
    v[:, 2:] = False
    x = constant(n, (3.0, 3.2, 3.0, 3.0))
    x[100:, 1] = 11.0
    tr = _run(p, x, v)
    assert tr.range[150:, 1].all() and not tr.valid[150:, 1].any()
    assert tr.valid[:, 0].all() and not tr.miscompare.any()
    assert (tr.quality[150:] == 1).all() and (tr.voted[150:] == 3.0).all()


@req("R-2.3.3-5")
def test_reset_removes_range_faults_of_all_four_and_restarts_the_count():
    p = params(range__persistence_s=0.1, consolidation__healing_s=100.0)
    n = 100
    x = constant(n, SPREAD)
    x[5:, 0] = 11.0
    x[5:, 3] = -11.0
    r = np.zeros(n, bool)
    r[40] = True
    tr = _run(p, x, reset=r)
    assert tr.range[39, [0, 3]].all()
    assert not tr.range[40].any() and tr.valid[40].all()
    assert not tr.range[40:50].any(), "the persistence counts again from zero"
    assert tr.range[55:, [0, 3]].all()


# -- 2.3.4 oscillation ------------------------------------------------------------------------


def _gain(p, w: float, n_periods: int = 40) -> float:
    """Steady-state gain of the voter's band-pass at ``w`` rad/s (from its own coefficients)."""
    d = p.derived
    bp = BandPass(1, d.bp_b0, d.bp_b2, d.bp_a1, d.bp_a2)
    rate = p.rate_hz
    n = int(n_periods * 2 * math.pi / w * rate)
    t = np.arange(n) / rate
    u = np.sin(w * t)
    y = np.array([bp.run(np.full((4, 1), v), None, None)[0, 0] for v in u])
    tail = y[n // 2 :]
    return float(np.max(np.abs(tail)))


@req("R-2.3.4-1")
def test_band_pass_unit_gain_at_the_geometric_centre():
    p = params()
    w0 = math.sqrt(4.0 * 49.0)
    assert _gain(p, w0) == pytest.approx(1.0, abs=0.01)
    assert _gain(p, 4.0) < 0.75 and _gain(p, 49.0) < 0.75  # a second order: -3 dB edges
    assert _gain(p, 1.0) < 0.3 and _gain(p, 200.0) < 0.4


@req("R-2.3.4-2")
def test_offset_removed_and_out_of_band_not_a_fault():
    p = params(miscompare__instant_threshold=50.0, miscompare__persistent_on=40.0,
               miscompare__persistent_off=30.0)  # fmt: skip
    n = 1500
    for w in (0.5, 250.0):
        x = constant(n, (3.0, 3.0, 3.0, 3.0))
        x[:, 1] = 7.0 + 1.8 * np.sin(w * np.arange(n) / 100)  # an offset of 4 and a sine
        tr = _run(p, x)
        assert not tr.osc_possible.any() and not tr.osc.any(), w
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[100:, 1] = 7.0  # a step is no oscillation
    assert not _run(p, x).osc_possible.any()


@req("R-2.3.4-3")
def test_oscillation_detected_at_the_lower_band_edge_and_only_above_the_threshold():
    p = params(oscillation__confirm_s=0.0, miscompare__instant_threshold=50.0,
               miscompare__persistent_on=40.0, miscompare__persistent_off=30.0)  # fmt: skip
    n = 1500
    g = _gain(p, 4.0)
    for amplitude, detected in ((1.15 / g, True), (0.9 / g, False)):
        x = constant(n, (3.0, 3.0, 3.0, 3.0))
        x[:, 1] += amplitude * np.sin(4.0 * np.arange(n) / 100)
        tr = _run(p, x)
        assert tr.osc[:, 1].any() == detected, amplitude


@req("R-2.3.4-4", "R-2.3.4-6")
def test_one_of_four_oscillating_possible_then_confirmed():
    p = params(oscillation__confirm_s=0.7, miscompare__persistent_on=40.0,
               miscompare__persistent_off=30.0)  # fmt: skip
    n = 700
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 2] += 1.6 * np.sin(14.0 * np.arange(n) / 100)
    tr = _run(p, x)
    k_p = int(np.argmax(tr.osc_possible[:, 2]))
    k_c = int(np.argmax(tr.osc[:, 2]))
    assert 0 < k_p < k_c, "a possible fault first"
    assert tr.valid[k_p:k_c, 2].all() and not tr.valid[k_c:, 2].any()
    assert (k_c - k_p) / 100 == pytest.approx(0.7, abs=0.015), "the time frame is a persistence"
    assert not tr.osc[:, [0, 1, 3]].any()


@req("R-2.3.4-4", "R-2.3.4-5")
@pytest.mark.parametrize("n_valid", [2, 1])
def test_no_oscillatory_fault_with_fewer_than_three_valid(n_valid):
    p = params(oscillation__confirm_s=0.0)
    n = 600
    v = np.zeros((n, 4), bool)
    v[:, :n_valid] = True
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 0] += 1.6 * np.sin(14.0 * np.arange(n) / 100)
    tr = _run(p, x, v)
    assert not tr.osc_possible.any() and not tr.osc.any()


@req("R-2.3.4-4")
def test_two_of_four_oscillating_is_no_fault():
    p = params()  # the paper's time frame (1 s) to wait for the others
    n = 600
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 0] += 1.6 * np.sin(14.0 * np.arange(n) / 100)
    x[:, 1] += 1.6 * np.sin(14.0 * np.arange(n) / 100 + 0.3)
    tr = _run(p, x)
    assert not tr.osc.any()


@req("R-2.3.4-7")
def test_possible_fault_withdrawn_when_the_others_oscillate_too():
    p = params(oscillation__confirm_s=1.5)
    n = 900
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    t = np.arange(n) / 100
    for i, start in enumerate((50, 150, 160, 170)):  # signal 1 first, the others 1 s later
        x[start:, i] += 1.6 * np.sin(14.0 * (t[start:] - start / 100))
    tr = _run(p, x)
    assert tr.osc_possible[:, 0].any()
    assert not tr.osc.any()
    assert not tr.osc_possible[400:].any()


@req("R-2.3.4-8")
def test_oscillatory_fault_removed_when_it_stops_or_by_reset():
    p = params(oscillation__confirm_s=0.2, consolidation__healing_s=0.0)
    n = 1400
    x = constant(n, (3.0, 3.0, 3.0, 3.0))
    x[:, 1] += 1.6 * np.sin(14.0 * np.arange(n) / 100)
    x[1000:, 1] = 3.0
    r = np.zeros(n, bool)
    r[500] = True
    tr = _run(p, x, reset=r)
    assert tr.osc[499, 1] and not tr.osc[500, 1], "Reset removes it in its cycle"
    assert tr.osc[600:1000, 1].any(), "still oscillating: declared again"
    # "only removed if the signal stops oscillating": no release while it oscillates
    k = 600 + int(np.argmax(tr.osc[600:, 1]))
    stop = int(np.argmax(~tr.osc[k:, 1])) + k
    assert stop > 1000 and not tr.osc[-1, 1]


@req("R-2.3.4-9")
def test_last_value_kept_for_the_vote_while_possible():
    p = params(oscillation__confirm_s=0.8)
    n = 500
    x = constant(n, (2.9, 3.1, 3.0, 3.2))
    x[:, 1] += 1.5 * np.sin(14.0 * np.arange(n) / 100)
    tr = _run(p, x)
    poss = np.flatnonzero(tr.osc_possible[:, 1])
    assert poss.size > 30
    k0 = poss[0]
    kept = x[k0 - 1, 1]
    for k in poss:
        assert tr.voted[k] == np.median([2.9, kept, 3.0, 3.2]), k


# -- 2.3.5 split -------------------------------------------------------------------------------


@req("R-2.3.5-1")
@pytest.mark.parametrize(
    ("values", "split"),
    [
        ((0.0, 0.1, 3.0, 3.1), True),  # two tight pairs 2.9 apart
        ((0.0, 0.1, 2.0, 2.1), False),  # the pairs 1.9 apart: below the larger threshold
        ((0.0, 0.3, 3.0, 3.1), False),  # a pair 0.3 wide: above the smaller threshold
        ((0.0, 1.5, 3.0, 3.1), False),  # three and one, not two and two
        ((3.1, 0.0, 3.0, 0.1), True),  # unordered
    ],
)
def test_two_by_two_scenario(values, split):
    p = params()
    x = constant(60, (1.5, 1.5, 1.5, 1.5))
    x[10:] = values
    tr = _run(p, x)
    assert tr.split_suspected[10:].any() == split


@req("R-2.3.5-2")
def test_no_split_unless_all_four_valid():
    p = params(range__persistence_s=0.0)
    x = constant(80, (1.5, 1.5, 1.5, 1.5))
    x[10:] = (0.0, 0.1, 3.0, 3.1)
    v = np.ones((80, 4), bool)
    v[:, 2] = False  # flagged
    assert not _run(p, x, v).split_suspected.any()
    x2 = x.copy()
    x2[:, 3] = 10.5  # out of range (held, and declared at once)
    assert not _run(p, x2).split_suspected.any()


@req("R-2.3.5-3", "R-2.3.5-4")
def test_suspected_holds_the_vote_then_confirmed_after_the_persistence():
    p = params(split__persistence_s=0.4)
    n = 200
    x = constant(n, SPREAD)
    x[50:] = (0.0, 0.1, 3.0, 3.1)
    tr = _run(p, x)
    held = np.median(SPREAD)
    k_c = int(np.argmax(tr.split_confirmed))
    assert tr.split_suspected[50:k_c].all()
    assert (k_c - 50) / 100 == pytest.approx(0.4, abs=0.015)
    assert (tr.voted[50:] == held).all(), "never the median of the two pairs"
    assert not np.isclose(tr.voted, 0.5 * 0.1 + 0.5 * 3.0).any()


@req("R-2.3.5-5", "R-2.4-3")
def test_split_removed_only_by_reset_which_zeroes_the_counter():
    p = params(split__persistence_s=0.2, consolidation__healing_s=0.1)
    n = 600
    x = constant(n, SPREAD)
    x[50:100] = (0.0, 0.1, 3.0, 3.1)  # confirmed at 70, then the pairs agree again
    r = np.zeros(n, bool)
    r[400] = True
    x[450:500] = (0.0, 0.1, 3.0, 3.1)  # a new split after the Reset
    tr = _run(p, x, reset=r)
    assert tr.split_confirmed[70:400].all(), "the healing time never removes it"
    assert not tr.valid[70:400].any()
    assert not tr.split_confirmed[400:470].any() and tr.valid[400:450].all()
    k = 400 + int(np.argmax(tr.split_confirmed[400:]))
    assert (k - 450) / 100 == pytest.approx(0.2, abs=0.015), "the counter starts from zero"


@req("R-2.3.5-5", "R-2.4-4", "R-D-13")
@pytest.mark.parametrize("persistence_s", [0.0, 0.05])
def test_held_reset_removes_a_standing_split_whatever_the_persistence(persistence_s):
    """2.3.5: "the Reset signal is used to remove the 2 by 2 split fault indication".
    2.4: Reset "causes the consolidated validities of all signals to be restored".

    No exception for a persistence of 0: in every cycle a held Reset is active the
    split is not confirmed and the four signals are valid; the split still standing is
    suspected (the voted value held, never the median of the two pairs) and is
    confirmed again after the Reset once its persistence has run.
    """
    p = params(split__persistence_s=persistence_s)
    n_split = round(persistence_s * 100)
    n = 80
    x = constant(n, (3.0, 3.05, 3.1, 3.15))
    x[10:, 2:] = (6.1, 6.15)
    r = np.zeros(n, bool)
    r[30:40] = True  # held for 10 cycles
    tr = _run(p, x, reset=r)
    held = 0.5 * 3.05 + 0.5 * 3.1
    assert tr.split_confirmed[10 + n_split : 30].all() and not tr.valid[10 + n_split : 30].any()
    assert not tr.split_confirmed[30:40].any(), "Reset removes the indication"
    assert tr.valid[30:40].all(), "and restores every validity"
    assert tr.split_suspected[30:40].all(), "the split still stands: suspected"
    # the counter restarts in every Reset cycle; the last one (39) counts 1
    k = 40 + int(np.argmax(tr.split_confirmed[40:]))
    assert k == max(40, 39 + n_split)  # counted from cycle 39: confirmed in 39 + n
    assert tr.split_confirmed[k:].all() and not tr.valid[k:].any()
    assert (tr.quality[10:] == 0).all() and (tr.voted[10:] == held).all()
    assert not np.isclose(tr.voted, 0.5 * 3.1 + 0.5 * 6.1).any(), "no mid-gap value"


# -- 2.4 consolidation -------------------------------------------------------------------------


@req("R-2.4-1")
def test_validity_is_0_for_any_fault_but_the_instantaneous_miscompare():
    p = params(range__persistence_s=0.0, consolidation__healing_s=0.0)
    x = constant(60, SPREAD)
    x[10:12, 0] = 10.5  # range
    x[20, 1] = 3.1 + 2.5  # instantaneous only
    v = np.ones((60, 4), bool)
    v[30:45, 2] = False  # flagged (window 10, 8 needed: from the third)
    tr = _run(p, x, v)
    assert not tr.valid[10:12, 0].any()
    assert tr.inst[20, 1] and tr.valid[20].all()
    assert not tr.valid[32:45, 2].any()
    fault = tr.flagged | tr.range | tr.miscompare | tr.osc | tr.split_confirmed[:, None]
    assert (tr.valid == ~fault).all()  # healing 0: the validity is exactly "no fault"


@req("R-2.4-2")
@pytest.mark.parametrize("healing_s", [0.0, 0.35, 1.0])
def test_restored_only_after_the_healing_time_from_the_last_fault(healing_s):
    p = params(range__persistence_s=0.0, consolidation__healing_s=healing_s)
    n = 300
    x = constant(n, SPREAD)
    x[10:20, 0] = 10.5
    x[25:27, 0] = 10.5  # a second fault: healing counts from its removal
    tr = _run(p, x)
    back = int(np.argmax(tr.valid[27:, 0])) + 27
    assert (back - 27) / 100 == pytest.approx(healing_s, abs=0.011)
    assert not tr.valid[10:20, 0].any() and not tr.valid[25:back, 0].any()


@req("R-2.4-4")
def test_reset_restores_all_validities():
    p = params(range__persistence_s=0.0, consolidation__healing_s=100.0)
    x = constant(40, SPREAD)
    x[5:10, 0] = 10.5
    x[5:10, 3] = -10.5
    r = np.zeros(40, bool)
    r[20] = True
    tr = _run(p, x, reset=r)
    assert not tr.valid[19, [0, 3]].any()
    assert tr.valid[20].all() and tr.quality[20] == 4


# -- 2.5 vote --------------------------------------------------------------------------------


@req("R-2.5-1", "R-2.5-3")
@pytest.mark.parametrize("seed", range(5))
def test_voted_value_is_the_median_of_the_used_signals(seed):
    p = params(miscompare__instant_threshold=50.0, miscompare__persistent_on=40.0,
               miscompare__persistent_off=30.0, consolidation__healing_s=0.0)  # fmt: skip
    rng = np.random.default_rng(seed)
    n = 300
    x = 3.0 + rng.normal(0, 0.05, (n, 4))
    v = rng.random((n, 4)) < 0.9
    v[0] = True
    tr = _run(p, x, v)
    held = x[0].copy()  # each signal's value: the last sample with validity 1 (2.3.1)
    for k in range(n):
        held = np.where(v[k], x[k], held)
        used = tr.used[k]
        if used.any():
            values = held[used]
            assert tr.voted[k] == pytest.approx(np.median(values), abs=1e-12), k
            assert values.min() <= tr.voted[k] <= values.max()


@req("R-2.5-2")
def test_frozen_when_no_signal_is_valid():
    p = params()
    v = np.ones((50, 4), bool)
    v[20:, :] = False
    x = constant(50, SPREAD)
    x[20:] = 7.0
    tr = _run(p, x, v)
    assert (tr.quality[25:] == 0).all()
    assert (tr.voted[25:] == np.median(SPREAD)).all()


@req("R-2.5-4")
def test_quality_is_the_number_of_signals_used():
    p = params(range__persistence_s=0.0)
    x = constant(40, SPREAD)
    x[10:, 0] = 10.5  # out
    x[20, 1] = 3.1 + 2.5  # instantaneous, one cycle
    v = np.ones((40, 4), bool)
    v[25:, 3] = False  # flagged from 27
    tr = _run(p, x, v)
    assert tr.quality[5] == 4 and tr.quality[15] == 3 and tr.quality[20] == 2
    assert tr.quality[30] == 2 and (tr.quality == tr.used.sum(axis=1)).all()


@req("R-2.5-5")
def test_reset_has_no_direct_effect_on_the_vote():
    p = params()
    x = constant(30, SPREAD)
    x += np.linspace(0, 0.3, 30)[:, None]
    r = np.zeros(30, bool)
    r[[5, 12, 13, 20]] = True
    a, b = _run(p, x, reset=r), _run(p, x)
    assert (a.voted == b.voted).all() and (a.quality == b.quality).all()


# -- 2.6 fading ------------------------------------------------------------------------------


@req("R-2.6-1", "R-2.6-2")
def test_an_instantaneous_miscompare_is_a_state_change_and_is_faded():
    p = params(fading__transition_s=0.5)
    x = constant(100, SPREAD)
    x[40:45, 3] = 3.1 + 2.5  # five cycles out of the vote: two state changes
    tr = _run(p, x)
    assert tr.voted[40] != tr.voted[39] and tr.quality[40] == 3
    assert tr.faded[40] == tr.faded[39], "the transition starts from the previous output"
    assert tr.voted[44] < tr.faded[44] < tr.faded[39]
    assert tr.faded[45] != tr.voted[45], "still fading after the signal came back"
    # a soft transition: the output never jumps by more than the voted step times Ts/Tt
    step = abs(tr.voted[40] - tr.voted[39])
    assert np.max(np.abs(np.diff(tr.faded[38:100]))) <= 2 * step * 0.01 / 0.5 + 1e-12


@req("R-2.6-2", "R-2.6-3")
def test_eq1_from_the_state_change_to_the_end_of_the_transition():
    p = params(fading__transition_s=0.2, range__persistence_s=0.0)
    n = 80
    x = constant(n, SPREAD)
    x[20:, 3] = 10.5  # signal 4 out from cycle 20: the vote drops from 3.1 to 3.0
    tr = _run(p, x)
    w_e, z = tr.faded[19], tr.voted[20]
    for j in range(21):
        r = min(j * 0.01 / 0.2, 1.0)
        assert tr.faded[20 + j] == pytest.approx(z * r + w_e * (1 - r), abs=1e-12), j
    assert (tr.faded[:20] == tr.voted[:20]).all() and (tr.faded[41:] == tr.voted[41:]).all()


@req("R-2.6-3")
def test_no_fading_without_a_state_change():
    p = params(fading__transition_s=1.0)
    x = constant(200, SPREAD) + np.sin(np.arange(200) / 20)[:, None] * 0.5
    tr = _run(p, x)
    assert (tr.faded == tr.voted).all(), "variations of the variable itself are not faded"


@req("R-2.6-4")
def test_a_change_during_a_transition_restarts_it_from_the_current_output():
    p = params(fading__transition_s=0.3, range__persistence_s=0.0)
    n = 100
    x = constant(n, SPREAD)
    x[20:, 3] = 10.5
    x[30:, 0] = -10.5
    tr = _run(p, x)
    w = tr.faded[29]
    for j in range(31):
        r = min(j * 0.01 / 0.3, 1.0)
        assert tr.faded[30 + j] == pytest.approx(tr.voted[30 + j] * r + w * (1 - r), abs=1e-12)


@req("R-2.6-5")
def test_reset_makes_the_output_the_voted_value():
    p = params(fading__transition_s=2.0, range__persistence_s=0.0)
    x = constant(100, SPREAD)
    x[20:, 3] = 10.5
    r = np.zeros(100, bool)
    r[50] = True
    tr = _run(p, x, reset=r)
    assert tr.faded[49] != tr.voted[49]
    assert tr.faded[50] == tr.voted[50]
    assert (tr.faded[50:] == tr.voted[50:]).all() or tr.faded[51] != tr.voted[51]


# -- decisions ---------------------------------------------------------------------------------


@req("R-D-4")
def test_instantaneous_only_for_valid_signals():
    p = params(flagged__window_cycles=1, flagged__min_valid_cycles=1)
    x = constant(30, SPREAD)
    x[10:, 0] = 9.0
    v = np.ones((30, 4), bool)
    v[10:, 0] = False
    tr = _run(p, x, v)
    assert not tr.inst[:, 0].any(), "a flagged signal is not instantaneous-miscompared"


@req("R-D-6")
def test_confirmed_split_fails_all_four_and_freezes_the_vote():
    p = params(split__persistence_s=0.1)
    x = constant(100, SPREAD)
    x[20:] = (0.0, 0.1, 3.0, 3.1)
    tr = _run(p, x)
    assert (tr.quality[20:] == 0).all()
    assert not tr.valid[30:].any() and (tr.voted[20:] == np.median(SPREAD)).all()


@req("R-D-7")
def test_half_cycles_counted_from_one_threshold_to_the_other():
    window = SlidingCount(1, np.array([100]), fill=False)
    none = np.zeros((4, 1), bool)
    side = np.zeros((4, 1), np.int8)
    counts = []
    for y in (0.0, 2.0, 2.0, 0.5, -2.0, -0.5, 2.0, 0.9, -0.9, 2.0):
        c, side = count_half_cycles(np.full((4, 1), y), side, 1.0, -1.0, window, none)
        counts.append(int(c[0, 0]))
    # the first excursion counts nothing; each crossing to the other side counts one
    assert counts == [0, 0, 0, 0, 1, 1, 2, 2, 2, 2]
    p = params()
    assert p.derived.osc_half_cycles == 2 * math.floor(2.0 * 4.0 / (2 * math.pi))


@req("R-D-7", "R-D-11")
@pytest.mark.parametrize("threshold", [0.5, 1.5])
def test_cycles_before_a_signals_first_value_count_no_half_cycle(threshold):
    """A signal with no value yet has no band-passed value: it is on neither side.

    So its first excursion after its first accepted sample counts nothing, as
    for a signal that had a value from power-on, whatever the threshold (one
    below 1 too: a filter output of 1 for "no value" would put it above).
    """
    p = params()
    d = p.derived
    w0 = math.sqrt(4.0 * 49.0)
    seq = 3.0 + 2.5 * np.sin(w0 * np.arange(60) / 100 + math.pi)  # goes below first
    none = np.zeros((4, 1), bool)

    def counts(prefix: int) -> tuple[list[int], list[float]]:
        bp = BandPass(1, d.bp_b0, d.bp_b2, d.bp_a1, d.bp_a2)
        window = SlidingCount(1, np.array([100]), fill=False)
        side = np.zeros((4, 1), np.int8)
        out, ys = [], []
        had = np.zeros((4, 1), bool)
        for k, v in enumerate([math.nan] * prefix + list(seq)):
            has = np.full((4, 1), k >= prefix)
            y = bp.run(np.full((4, 1), v), has, has & ~had)
            had = had | has
            c, side = count_half_cycles(y, side, threshold, -threshold, window, none)
            if k >= prefix:
                out.append(int(c[0, 0]))
            else:
                ys.append(float(y[0, 0]))
        return out, ys

    from_power_on, _ = counts(0)
    late, before = counts(5)
    assert before == [0.0] * 5, "no band-passed value before the first sample"
    assert late == from_power_on
    assert from_power_on[-1] > 0, "the sine is seen: the test can tell the two apart"


@req("R-D-10")
def test_power_on_first_vote_is_the_median_unfaded_with_no_miscompare():
    p = params(fading__transition_s=1.0)
    bank = VoterBank(p)
    out = bank.step(np.array([SPREAD]), np.ones((1, 4), bool), np.zeros(1, bool))
    # the voter starts at 0.0, 3 away from every signal: no previous vote to compare with
    assert not out.inst.any() and out.quality[0] == 4
    assert out.voted[0] == np.median(SPREAD) and out.faded[0] == out.voted[0]
    assert out.valid.all() and (bank.state.filt == 0.0).all()


@req("R-D-14")
def test_band_pass_is_the_prewarped_bilinear_second_order():
    p = params()
    d = p.derived
    wl, wh = 4.0, 49.0
    w0, bw = math.sqrt(wl * wh), wh - wl
    for w in (2.0, 4.0, 14.0, 30.0, 49.0, 100.0):
        z = complex(math.cos(w * d.ts), math.sin(w * d.ts))
        h = (d.bp_b0 + d.bp_b2 / z**2) / (1 + d.bp_a1 / z + d.bp_a2 / z**2)
        # the bilinear map of s: frequency pre-warped at w0
        wa = w0 * math.tan(w * d.ts / 2) / math.tan(w0 * d.ts / 2)
        ha = bw * 1j * wa / ((1j * wa) ** 2 + bw * 1j * wa + w0**2)
        assert abs(h - ha) < 1e-9, w
    # starts in the steady state of its first sample: no ringing from the offset
    bp = BandPass(1, d.bp_b0, d.bp_b2, d.bp_a1, d.bp_a2)
    u = np.full((4, 1), 7.0)
    ys = [bp.run(u, None, u > 0 if k == 0 else None)[0, 0] for k in range(50)]
    assert max(abs(y) for y in ys) < 1e-12


def _lane_script(kind: int, n: int, rng: np.random.Generator):
    """One lane's (values, validities, reset) of fault kind ``kind`` (0..5)."""
    t = np.arange(n) / 100
    x = np.tile(np.array([2.9, 3.0, 3.2, 3.4]) + rng.normal(0, 0.01, 4), (n, 1))
    x += rng.normal(0, 0.005, (n, 4))
    v = np.ones((n, 4), bool)
    r = np.zeros(n, bool)
    a, b = sorted(rng.integers(10, n - 10, 2))
    i = int(rng.integers(0, 4))
    if kind == 1:  # a step: miscompare, then a Reset
        x[a:, i] += 2.5
        r[b] = True
    elif kind == 2:  # oscillation
        x[a:, i] += 1.6 * np.sin(14.0 * t[a:])
    elif kind == 3:  # a 2-by-2 split, then a Reset while it stands
        x[a:, 2:] += 3.0
        r[b] = True
    elif kind == 4:  # input validity drop-outs, NaN and out of range
        v[a : a + 15, i] = False
        x[b : b + 3, (i + 1) % 4] = np.nan
        x[a:b, (i + 2) % 4] = 10.5
    elif kind == 5:  # a random mix
        v &= rng.random((n, 4)) > 0.05
        x[rng.random((n, 4)) < 0.02] += 3.0
        r[rng.random(n) < 0.01] = True
    return x, v, r


@req("R-D-20")
@pytest.mark.parametrize("lanes, n", [(6, 500), (33, 160)])
def test_each_lane_is_a_one_lane_voter_of_its_own(lanes, n):
    """Mixed parameters and faults, lane by lane, against one-lane voters of the same."""
    variants = [
        params(),
        params(range__persistence_s=0.0, consolidation__healing_s=0.0, fading__transition_s=0.0),
        params(
            oscillation__confirm_s=0.2,
            miscompare__persistent_on=0.8,
            miscompare__persistent_off=0.4,
            flagged__window_cycles=5,
            flagged__min_valid_cycles=3,
        ),
        params(
            split__persistence_s=0.1,
            consolidation__persistence_s=0.05,
            oscillation__window_s=3.0,
            oscillation__band_low_rad_s=3.0,
            consolidation__healing_s=0.5,
        ),
    ]
    rng = np.random.default_rng(lanes)
    plist = [variants[k % len(variants)] for k in range(lanes)]
    scripts = [_lane_script(k % 6, n, rng) for k in range(lanes)]
    x = np.stack([s[0] for s in scripts], axis=1)  # (n, B, 4)
    v = np.stack([s[1] for s in scripts], axis=1)
    r = np.stack([s[2] for s in scripts], axis=1)
    together = VoterBank(plist).run(x, v, r)
    for lane in range(lanes):
        alone, got = drive(plist[lane], *scripts[lane]), Trace(together, lane)
        for name in VoterOutput.__dataclass_fields__:
            assert np.array_equal(getattr(got, name), getattr(alone, name)), (lane, name)
    # the lanes are not alike: a bank that voted one lane for all would not pass
    voted = np.array([o.voted for o in together])
    assert len({tuple(np.round(voted[:, k], 9)) for k in range(lanes)}) == lanes
