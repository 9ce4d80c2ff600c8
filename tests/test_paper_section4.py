"""The paper's section 4 acceptance test, rebuilt from its text.

Parameters as the paper gives them (config/params/paper.yaml), inputs from
gateway.core.scenario.paper_section4(); every event the paper reports is checked:
times within 0.3 s of the paper's, values exact where the paper gives them.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from kit import ROOT

from gateway.core.scenario import paper_section4
from gateway.files.paramfile import load_params
from gateway.voter import VoterBank, VoterOutput

TOL = 0.3  # seconds


@pytest.fixture(scope="module")
def run():
    """Outputs of the whole scenario as arrays indexed [cycle, signal]."""
    params = load_params(ROOT / "config" / "params" / "paper.yaml")
    sc = paper_section4(rate_hz=params.rate_hz)
    outs = VoterBank(params).run(sc.values, sc.validities, sc.reset)
    cols = {
        name: np.array([getattr(o, name)[0] for o in outs])
        for name in VoterOutput.__dataclass_fields__
    }
    cols["t"] = sc.t
    cols["x"] = sc.values
    return cols


def first(run, mask: np.ndarray, after: float = 0.0) -> float:
    """Time of the first cycle at or after ``after`` where ``mask`` holds."""
    idx = np.flatnonzero(mask & (run["t"] >= after))
    assert idx.size, f"the event never happens after t={after}"
    return float(run["t"][idx[0]])


def at(run, t: float) -> int:
    return int(np.searchsorted(run["t"], t - 1e-9))


@pytest.mark.req("R-2.5-1", "R-D-10")
def test_start_median_of_four(run):
    # "the voted value ... is 3.1 in the beginning of the test"
    assert run["voted"][0] == pytest.approx(3.1, abs=1e-12)
    assert run["quality"][0] == 4
    assert run["valid"][0].all()


@pytest.mark.req("R-2.3.2-2")
def test_spike_on_signal_2_is_instantaneous_only(run):
    # 4.5 s: the spike is caught by the instantaneous miscompare: quality 3, voted 3.0
    t_inst = first(run, run["inst"][:, 1])
    assert t_inst == pytest.approx(4.5, abs=TOL)
    k = at(run, t_inst)
    assert run["quality"][k] == 3
    assert run["voted"][k] == pytest.approx(3.0, abs=1e-12)
    assert run["valid"][k, 1], "the consolidated validity of signal 2 stays 1"
    # and recovers as soon as the peak is over, without a persistent miscompare
    k_back = at(run, 4.8)
    assert run["quality"][k_back] == 4
    assert run["voted"][k_back] == pytest.approx(3.1, abs=1e-12)
    assert not run["miscompare"][: at(run, 5.0), 1].any()


@pytest.mark.req("R-2.3.2-2", "R-2.3.2-3", "R-2.3.2-4", "R-2.4-2", "R-D-1")
def test_drift_on_signal_2(run):
    # just after the drift starts, signal 2 leaves the middle: median 3.2 (3.4 and 3.0)
    k = at(run, 6.0)
    assert run["voted"][k] == pytest.approx(3.2, abs=1e-12)
    assert run["quality"][k] == 4
    # instantaneous miscompare around 6.7 s, voted 3.0 = middle of 3.4, 3.0, 2.9
    t_inst = first(run, run["inst"][:, 1], after=5.0)
    assert t_inst == pytest.approx(6.7, abs=TOL)
    k = at(run, t_inst)
    assert run["voted"][k] == pytest.approx(3.0, abs=1e-12)
    assert run["quality"][k] == 3
    # persistent miscompare at about 7.6 s: consolidated validity 0
    t_mis = first(run, run["miscompare"][:, 1])
    assert t_mis == pytest.approx(7.6, abs=TOL)
    assert first(run, ~run["valid"][:, 1]) == t_mis
    # recovery at 9 s, miscompare removed around 11.5 s, valid after the 10 s healing
    t_clear = first(run, ~run["miscompare"][:, 1], after=t_mis)
    assert t_clear == pytest.approx(11.5, abs=TOL)
    t_valid = first(run, run["valid"][:, 1], after=t_mis)
    assert t_valid == pytest.approx(21.5, abs=TOL)
    assert t_valid - t_clear == pytest.approx(10.0, abs=0.011)


@pytest.mark.req("R-2.3.4-2", "R-2.5-3", "R-D-2")
def test_out_of_band_oscillation_on_signal_3(run):
    k0 = at(run, 12.5)
    # 1 rad/s is below the 4..49 rad/s band: never an oscillatory indication
    assert not run["osc_possible"][:, 2].any()
    assert not run["osc"][:, 2].any()
    # the peaks trip the instantaneous miscompare before the persistent one
    t_inst = first(run, run["inst"][:, 2], after=12.5)
    t_mis = first(run, run["miscompare"][:, 2])
    assert 12.5 < t_inst < t_mis
    assert t_mis == pytest.approx(17.5, abs=TOL)
    assert not run["miscompare"][k0 : at(run, t_mis), 2].any()
    # validity 0, voted 3.15 = median of 3.4 and 2.9; quality 2 (R-D-2: the text's "3" is a slip)
    k = at(run, t_mis)
    assert not run["valid"][k, 2]
    assert run["voted"][k] == pytest.approx(3.15, abs=1e-12)
    assert run["quality"][k] == 2
    # the median keeps the voted value between the other valid signals meanwhile
    window = slice(k0, at(run, t_mis))
    assert (run["voted"][window] >= 2.9 - 1e-12).all()
    assert (run["voted"][window] <= 3.4 + 1e-12).all()


@pytest.mark.req("R-2.4-2", "R-D-1")
def test_signal_2_back_at_21_5(run):
    t_valid = first(run, run["valid"][:, 1], after=12.0)
    assert t_valid == pytest.approx(21.5, abs=TOL)
    k = at(run, t_valid)
    assert run["quality"][k] == 3  # signals 1, 2 and 4
    assert run["voted"][k] == pytest.approx(3.2, abs=1e-12)


@pytest.mark.req("R-2.3.2-5")
def test_signal_1_freezes_at_zero(run):
    t_inst = first(run, run["inst"][:, 0], after=29.0)
    assert t_inst == pytest.approx(30.0, abs=TOL)
    k = at(run, t_inst)
    assert run["voted"][k] == pytest.approx(3.05, abs=1e-12)  # mean of 3.2 and 2.9
    t_mis = first(run, run["miscompare"][:, 0])
    assert 30.0 < t_mis < 34.0  # "a few seconds later"
    k = at(run, t_mis)
    assert not run["valid"][k, 0]
    assert run["quality"][k] == 2
    # the instantaneous flag returns to 0: disabled with two valid signals
    assert not run["inst"][k:, 0].any()
    assert not run["inst"][k : at(run, 35.0)].any()


@pytest.mark.req("R-2.3.2-6", "R-2.5-2", "R-D-3", "R-D-5")
def test_signal_2_saturates_and_both_fail(run):
    k = at(run, 35.0)
    assert run["voted"][k] == pytest.approx(6.45, abs=1e-12)  # median of 2.9 and 10
    assert run["quality"][k] == 2
    assert not run["range"].any(), "10 is the limit itself: in range (R-D-3)"
    assert not run["inst"][k:].any(), "disabled with two valid signals"
    t_fail = first(run, run["quality"] == 0, after=35.0)
    assert t_fail == pytest.approx(36.0, abs=TOL)
    kf = at(run, t_fail)
    assert not run["valid"][kf, 1] and not run["valid"][kf, 3]
    assert run["miscompare"][kf, 1] and run["miscompare"][kf, 3]
    # from then on quality 0 and the voted value frozen
    assert (run["quality"][kf:] == 0).all()
    assert (run["voted"][kf:] == run["voted"][kf - 1]).all()
    assert run["voted"][-1] == pytest.approx(6.45, abs=1e-12)
    assert run["faded"][-1] == run["voted"][-1]


def _window(run, t0: float, t1: float) -> slice:
    """The cycles from ``t0`` up to (not including) ``t1``."""
    k0, k1 = at(run, t0), at(run, t1)
    assert k1 > k0, (t0, t1)
    return slice(k0, k1)


def _expect(run, w: slice, quality: int, valid: tuple[int, ...], voted: float | None,
            inst: tuple[int, ...] = (0, 0, 0, 0)) -> None:  # fmt: skip
    """Every cycle of the window votes ``voted`` at ``quality`` with these validities."""
    where = f"t = {run['t'][w.start]:.2f}..{run['t'][w.stop - 1]:.2f} s"
    assert (run["quality"][w] == quality).all(), (where, set(run["quality"][w].tolist()))
    assert (run["valid"][w] == np.array(valid, bool)).all(), where
    assert (run["inst"][w] == np.array(inst, bool)).all(), where
    if voted is not None:
        assert np.allclose(run["voted"][w], voted, rtol=0, atol=1e-12), where


@pytest.mark.req("R-2.3.2-2", "R-2.3.2-3", "R-2.3.2-5", "R-2.3.2-6", "R-2.4-2", "R-2.5-1",
                 "R-2.5-2", "R-2.5-4", "R-D-1", "R-D-2", "R-D-5")  # fmt: skip
def test_every_window_between_the_events(run):
    """Between the paper's events: what is voted, at what quality, with which validities."""
    t_inst2 = first(run, run["inst"][:, 1], after=5.0)
    t_mis2 = first(run, run["miscompare"][:, 1])
    t_clear2 = first(run, ~run["miscompare"][:, 1], after=t_mis2)
    t_mis3 = first(run, run["miscompare"][:, 2])
    t_valid2 = first(run, run["valid"][:, 1], after=t_mis2)
    t_mis1 = first(run, run["miscompare"][:, 0])
    t_fail = first(run, run["quality"] == 0, after=35.0)
    assert t_inst2 < t_mis2 < t_clear2 < 12.5 < t_mis3 < t_valid2 < 30.0 < t_mis1 < 35.0 < t_fail

    _expect(run, _window(run, 0.0, 4.5), 4, (1, 1, 1, 1), 3.1)
    # the spike (0.1 s): out of the vote, quality 3, validity kept
    _expect(run, _window(run, 4.5, 4.6), 3, (1, 1, 1, 1), 3.0, inst=(0, 1, 0, 0))
    _expect(run, _window(run, 4.6, 5.0), 4, (1, 1, 1, 1), 3.1)
    # the drift, before the instantaneous miscompare: the median of the four
    w = _window(run, 5.0, t_inst2)
    _expect(run, w, 4, (1, 1, 1, 1), None)
    med = np.median(run["x"][w], axis=1)
    assert np.allclose(run["voted"][w], med, rtol=0, atol=1e-12)
    beyond = run["x"][w][:, 1] > 3.4  # "it does not affect the median anymore": 3.2
    assert beyond.any() and np.allclose(run["voted"][w][beyond], 3.2, rtol=0, atol=1e-12)
    # instantaneous, then persistent miscompare of signal 2
    _expect(run, _window(run, t_inst2, t_mis2), 3, (1, 1, 1, 1), 3.0, inst=(0, 1, 0, 0))
    _expect(run, _window(run, t_mis2, 12.5), 3, (1, 0, 1, 1), 3.0)
    assert run["miscompare"][_window(run, t_mis2, t_clear2), 1].all()
    assert not run["miscompare"][_window(run, t_clear2, 30.0), 1].any()
    # the oscillation of signal 3: still voted except while its peaks are too far
    w = _window(run, 12.5, t_mis3)
    assert (run["valid"][w] == np.array((1, 0, 1, 1), bool)).all()
    assert not run["inst"][w][:, [0, 1, 3]].any()
    assert (run["quality"][w] == 3 - run["inst"][w][:, 2]).all()
    for k in range(w.start, w.stop):
        used = [run["x"][k, i] for i in (0, 2, 3) if run["used"][k, i]]
        assert run["voted"][k] == pytest.approx(np.median(used), abs=1e-12), run["t"][k]
    assert run["inst"][w][:, 2].any()
    # signals 1 and 4 only, until signal 2 is back (R-D-2: quality 2, not 3)
    _expect(run, _window(run, t_mis3, t_valid2), 2, (1, 0, 0, 1), 3.15)
    _expect(run, _window(run, t_valid2, 30.0), 3, (1, 1, 0, 1), 3.2)
    # signal 1 frozen at zero: instantaneous first, then persistent
    _expect(run, _window(run, 30.0, t_mis1), 2, (1, 1, 0, 1), 3.05, inst=(1, 0, 0, 0))
    _expect(run, _window(run, t_mis1, 35.0), 2, (0, 1, 0, 1), 3.05)
    # signal 2 saturated at the limit: in range, averaged with signal 4, then both fail
    _expect(run, _window(run, 35.0, t_fail), 2, (0, 1, 0, 1), 6.45)
    _expect(run, _window(run, t_fail, 40.0), 0, (0, 0, 0, 0), 6.45)


@pytest.mark.req("R-2.6-2", "R-2.6-3", "R-D-16")
def test_faded_equals_voted_outside_the_transitions(run):
    """The faded value leaves the voted one only within a transition time of a state change."""
    used = run["used"]
    change = np.concatenate([[False], (used[1:] != used[:-1]).any(axis=1)])
    n_t = 50  # transition_s 0.5 s at 100 Hz
    recent = np.convolve(change.astype(int), np.ones(n_t, int))[: len(change)] > 0
    assert (run["faded"][~recent] == run["voted"][~recent]).all()
    assert (run["faded"][recent] != run["voted"][recent]).any()


def test_no_other_fault_types(run):
    assert not run["flagged"].any()
    assert not run["range"].any()
    assert not run["split_suspected"].any() and not run["split_confirmed"].any()
    assert not run["osc_possible"].any() and not run["osc"].any()


def test_quality_levels_in_order(run):
    # the sequence of distinct quality levels the paper describes
    q = run["quality"]
    levels = [int(q[0])] + [int(v) for a, v in itertools.pairwise(q) if v != a]
    assert levels[0] == 4 and levels[-1] == 0
    assert set(levels) == {0, 2, 3, 4}
