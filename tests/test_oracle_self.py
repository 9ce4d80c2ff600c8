"""The oracle checked against the paper itself, not only against the bank.

Hand-built situations taken from the paper's section 2 (each test cites it) and
the section 4 acceptance timeline. (That the shared scenarios exercise every
module is measured in tests/test_strategies.py.)
"""

from __future__ import annotations

import copy
import math
from typing import Any

from oracle import OracleVoter, median

from gateway.files.paramfile import params_from_mapping

OK4 = [True] * 4
PAPER4 = [3.4, 3.2, 3.0, 2.9]


def mapping(**overrides: dict[str, Any]) -> dict[str, Any]:
    """The example parameter file of docs/voter.md (section 4 values), with sections patched."""
    m: dict[str, Any] = {
        "rate_hz": 100,
        "flagged": {"window_cycles": 10, "min_valid_cycles": 8},
        "range": {"lower": -10.0, "upper": 10.0, "persistence_s": 0.2},
        "miscompare": {
            "instant_threshold": 2.0,
            "persistent_on": 1.5,
            "persistent_off": 1.0,
            "filter_tau_s": 2.0,
        },
        "oscillation": {
            "band_low_rad_s": 4.0,
            "band_high_rad_s": 49.0,
            "amplitude_threshold": 1.0,
            "window_s": 2.0,
            "confirm_s": 1.0,
        },
        "split": {"small_threshold": 0.2, "large_threshold": 2.0, "persistence_s": 0.5},
        "consolidation": {"healing_s": 10.0, "persistence_s": 0.0},
        "fading": {"transition_s": 0.5},
    }
    for section, patch in overrides.items():
        m[section] = {**m[section], **patch}
    return m


def voter(**overrides: dict[str, Any]) -> OracleVoter:
    return OracleVoter(params_from_mapping(mapping(**overrides)))


def run(o: OracleVoter, x: list[float], n: int, iv: list[bool] = OK4) -> dict[str, Any]:
    """``n`` identical cycles; the last output."""
    out: dict[str, Any] = {}
    for _ in range(n):
        out = o.step(x, iv, False)
    return out


def test_median_of_section4_signals_is_3_1() -> None:
    """Section 4: 3.4, 3.2, 3.0, 2.9 vote 3.1 with quality 4; 2.5: median of 1..4 values."""
    o = voter()
    out = o.step(PAPER4, OK4, False)
    assert out["voted"] == 3.1
    assert out["faded"] == 3.1  # the priming cycle is not faded
    assert out["quality"] == 4
    assert out["valid"] == OK4 and out["used"] == OK4
    assert median([3.4, 2.9]) == 3.15
    assert median([3.0, 3.4, 2.9]) == 3.0
    assert median([6.0]) == 6.0


def test_spike_is_instantaneous_miscompare_only() -> None:
    """2.3.2 / section 4 at 4.5 s: a short peak leaves the vote, validity stays 1."""
    o = voter()
    run(o, PAPER4, 50)
    out = o.step([3.4, 6.0, 3.0, 2.9], OK4, False)
    assert out["inst"] == [False, True, False, False]
    assert out["valid"] == OK4
    assert out["used"] == [True, False, True, True]
    assert out["voted"] == 3.0 and out["quality"] == 3
    out = run(o, PAPER4, 1)
    assert out["voted"] == 3.1 and out["quality"] == 4 and not any(out["miscompare"])


def test_invalid_input_holds_previous_value() -> None:
    """2.3.1: with input validity 0 the previous value is held, the new one discarded."""
    o = voter()
    run(o, PAPER4, 20)
    out = o.step([3.4, 99.0, 3.0, 2.9], [True, False, True, True], False)
    assert out["voted"] == 3.1 and not any(out["flagged"])  # window 10, 8 needed
    out = o.step([3.4, math.nan, 3.0, 2.9], OK4, False)  # non-finite = invalid
    assert out["voted"] == 3.1 and not any(out["flagged"])
    out = run(o, [3.4, 99.0, 3.0, 2.9], 1, [True, False, True, True])
    assert out["flagged"] == [False, True, False, False]
    assert out["valid"] == [True, False, True, True]


def test_range_limits_inclusive_and_persistence() -> None:
    """2.3.3 / R-D-3: a value on the limit is in range; beyond it, declared after n(T)."""
    o = voter(range={"upper": 3.4}, consolidation={"healing_s": 0.0})
    out = run(o, PAPER4, 10)  # signal 1 sits on the upper limit
    assert not any(out["range"]) and out["used"] == OK4 and out["voted"] == 3.1
    beyond = [3.4, 3.5, 3.0, 2.9]
    held = [o.step(beyond, OK4, False) for _ in range(21)]
    assert not any(h["range"][1] for h in held[:20])  # counter 1..20 <= n = 20
    assert held[0]["voted"] == 3.1  # signal 2 holds 3.2 meanwhile
    assert held[20]["range"] == [False, True, False, False]
    assert held[20]["valid"][1] is False
    out = o.step(PAPER4, OK4, False)  # in range again: cleared at once
    assert out["range"] == [False] * 4 and out["valid"] == OK4  # healing 0


def test_reset_restores_validities() -> None:
    """2.4 / R-D-8: Reset clears every indication, validities restored in that cycle."""
    o = voter()
    run(o, PAPER4, 10)
    out = run(o, [3.4, 12.0, 3.0, 2.9], 30)
    assert out["valid"] == [True, False, True, True] and out["range"][1]
    out = o.step([3.4, 12.0, 3.0, 2.9], OK4, True)
    assert out["valid"] == OK4 and not any(out["range"])
    assert out["faded"] == out["voted"]


def test_confirmed_split_fails_all_until_reset() -> None:
    """2.3.5 / R-D-6: suspected holds the vote; confirmed fails all four; only Reset clears."""
    o = voter(consolidation={"healing_s": 0.1})
    run(o, [1.0] * 4, 10)
    split = [2.05, 2.1, -0.05, -0.1]  # pairs 0.05 apart, middle gap 2.15 > 2.0
    out = o.step(split, OK4, False)
    assert out["split_suspected"] and not out["split_confirmed"]
    assert out["voted"] == 1.0 and out["quality"] == 0 and out["valid"] == OK4
    outs = [o.step(split, OK4, False) for _ in range(50)]
    assert all(h["split_suspected"] for h in outs[:49])  # counter 2..50 <= n = 50
    assert outs[49]["split_confirmed"] and not outs[49]["split_suspected"]
    assert outs[49]["valid"] == [False] * 4 and outs[49]["quality"] == 0
    out = run(o, [1.0] * 4, 200)  # scenario gone, far beyond the healing time
    assert out["split_confirmed"] and out["valid"] == [False] * 4 and out["voted"] == 1.0
    out = o.step([1.0] * 4, OK4, True)
    assert not out["split_confirmed"] and out["valid"] == OK4 and out["quality"] == 4


def test_two_valid_rule_fails_both() -> None:
    """2.3.2 / R-D-5: with two valid signals a miscompare fault fails both."""
    o = voter(miscompare={"filter_tau_s": 0.1}, consolidation={"healing_s": 0.05})
    base = [1.0, 1.0, 1.1, 0.9]
    run(o, base, 10)
    drop = [True, True, False, False]
    out = run(o, base, 5, drop)
    assert out["valid"] == drop and out["voted"] == 1.0
    # signal 1 drifts away: no instantaneous miscompare with two valid signals
    drifted = [5.0, 1.0, 1.1, 0.9]  # |x - voted| = 2 for both, above ON = 1.5
    out = run(o, drifted, 1, drop)
    assert not any(out["inst"]) and out["voted"] == 3.0
    before = out
    for _ in range(200):
        if not all(out["valid"][:2]):
            break
        before = out
        out = o.step(drifted, drop, False)
    assert before["quality"] == 2
    assert out["miscompare"][:2] == [True, True]
    assert out["valid"] == [False] * 4 and out["quality"] == 0
    assert out["voted"] == 3.0  # frozen
    assert out["miscompare"][2:] == [False, False]
    # signals 3 and 4 come back and move the vote: then neither 1 nor 2 miscompares
    # (the partner's indication goes with signal 1's), and both heal
    out = run(o, base, 400)
    assert out["valid"] == OK4 and out["voted"] == 1.0


def test_oscillatory_fault_one_of_four() -> None:
    """2.3.4: one in-band oscillating signal among three calm ones is possible, then confirmed."""
    o = voter(miscompare={"persistent_on": 5.0, "persistent_off": 4.0})
    ts = 0.01
    seen_possible = seen_confirmed = False
    first_possible = None
    for k in range(600):
        x = [1.0, 1.0 + 2.0 * math.sin(14.0 * k * ts), 1.0, 1.0]
        out = o.step(x, OK4, False)
        if out["osc_possible"][1]:
            seen_possible = True
            first_possible = first_possible if first_possible is not None else k
            assert out["used"][1] and not out["osc"][1]
            assert not out["inst"][1]  # no instantaneous miscompare while possible
        if out["osc"][1]:
            seen_confirmed = True
            assert out["valid"][1] is False and not out["osc_possible"][1]
    assert seen_possible and seen_confirmed and first_possible is not None


def test_real_oscillation_is_not_a_fault() -> None:
    """2.3.4: when all four oscillate, no oscillatory fault is declared."""
    o = voter()
    for k in range(600):
        x = [1.0 + 2.0 * math.sin(14.0 * k * 0.01) for _ in range(4)]
        out = o.step(x, OK4, False)
        assert not any(out["osc"]) and not any(out["osc_possible"])


def test_fading_eq1() -> None:
    """2.6 Eq. (1): after a state change the output moves linearly from the previous one."""
    o = voter(fading={"transition_s": 0.1})
    drop4 = [True, True, True, False]
    out = run(o, PAPER4, 5)
    for _ in range(10):  # window 10, 8 ones needed: flagged in the third invalid cycle
        before = out
        out = o.step(PAPER4, drop4, False)
        if out["flagged"][3]:
            break
    assert out["flagged"][3] and out["used"] == [True, True, True, False]
    assert before["faded"] == 3.1 and out["voted"] == 3.2
    assert out["faded"] == 3.1  # r = 0: the previous output
    for j in range(1, 12):
        h = o.step(PAPER4, drop4, False)
        r = j * (0.01 / 0.1)
        want = 3.2 if r >= 1 else 3.2 * r + 3.1 * (1 - r)
        assert h["faded"] == want, j


def test_section4_timeline() -> None:
    """Section 4 acceptance test (with R-D-1 and R-D-2): the paper's times, +- 0.3 s."""
    o = voter()
    events: dict[str, float] = {}
    at: dict[float, dict[str, Any]] = {}
    for k in range(4000):
        t = k / 100
        x = list(PAPER4)
        if 4.5 <= t < 4.53:
            x[1] = 6.0
        if 5.0 <= t < 9.0:
            x[1] = 3.2 + (8.0 - 3.2) * (t - 5.0) / 4.0
        if t >= 12.5:
            x[2] = 3.0 + 2.5 * math.sin(1.0 * (t - 12.5))
        if t >= 30.0:
            x[0] = 0.0
        if t >= 35.0:
            x[1] = 10.0
        out = o.step(x, OK4, False)
        at[round(t, 2)] = out
        if t >= 5.0 and out["inst"][1]:
            events.setdefault("inst2", t)
        if out["miscompare"][1]:
            events.setdefault("mis2", t)
        if "mis2" in events and t < 30 and not out["miscompare"][1]:
            events.setdefault("mis2_off", t)
        if "mis2_off" in events and out["valid"][1]:
            events.setdefault("valid2", t)
        if not out["valid"][2]:
            events.setdefault("fail3", t)
        if t >= 35.0 and out["quality"] == 0:
            events.setdefault("fail24", t)
    for name, paper_t in {
        "inst2": 6.7,
        "mis2": 7.6,
        "mis2_off": 11.5,
        "valid2": 21.5,
        "fail3": 17.5,
        "fail24": 36.0,
    }.items():
        assert abs(events[name] - paper_t) <= 0.3, (name, events[name], paper_t)
    assert at[4.5]["voted"] == 3.0 and at[4.5]["quality"] == 3
    assert at[5.5]["voted"] == 3.2  # the drifting signal no longer affects the median
    assert at[7.0]["voted"] == 3.0
    assert at[18.0]["voted"] == 3.15 and at[18.0]["quality"] == 2  # R-D-2
    assert at[35.5]["voted"] == 6.45 and not any(at[35.5]["inst"])
    assert at[39.99]["quality"] == 0 and at[39.99]["voted"] == 6.45  # frozen


def test_state_copy_continues_identically() -> None:
    """A deep copy of the oracle is a full state snapshot (used by the round-trip test)."""
    o = voter(oscillation={"band_low_rad_s": 10.0}, split={"persistence_s": 0.05})
    xs = [[1.0 + 0.5 * math.sin(0.3 * k), 1.0, 1.2, 0.9 + (k > 150) * 2.0] for k in range(300)]
    for x in xs[:100]:
        o.step(x, OK4, False)
    twin = copy.deepcopy(o)
    for x in xs[100:]:
        assert o.step(x, OK4, False) == twin.step(x, OK4, False)
