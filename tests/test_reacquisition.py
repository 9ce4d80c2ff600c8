"""Re-acquisition after a total outage (R-D-21): every input validity 0 for longer than
``reacquisition.time_s``, and the next cycle with a valid signal starts as at power-on.

"As at power-on" is checked exactly: from the re-acquiring cycle on, the lane's outputs
and state are, field by field, those of a newly constructed bank given the same inputs.
The runs through a DBC (a lost frame, a shared invalid flag) are in test_dbc_mapping.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from kit.voter import assert_same_fields, constant, drive, mapping, params, tile_lanes

from gateway.core.events import FaultDiff
from gateway.files.paramfile import params_from_mapping
from gateway.voter import Params, VoterBank, VoterOutput

req = pytest.mark.req
SPREAD = (2.9, 3.0, 3.2, 3.4)


def outage_run(
    n: int = 1500, start: int = 300, length: int = 400, shift: float = 4.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The four signals at SPREAD, every input validity 0 for ``length`` cycles from
    ``start`` (garbage behind the flags), back ``shift`` higher: the variable moved."""
    x = constant(n, SPREAD)
    x[start + length :] += shift
    x[start : start + length] = 1e6
    v = np.ones((n, 4), bool)
    v[start : start + length] = False
    return x, v, np.zeros(n, bool)


def lane(out: VoterOutput, b: int) -> VoterOutput:
    return VoterOutput(**{f.name: getattr(out, f.name)[b : b + 1] for f in dataclasses.fields(out)})


@req("R-D-21", "R-2.3.2-1", "R-2.5-2")
def test_a_moved_value_after_a_total_outage_is_voted_again_at_quality_4():
    """With re-acquisition (the default) the first cycle back votes the four signals; off,
    the four miscompare against the vote frozen before the outage, for good (the paper's
    comparison with "the voted value in the previous cycle", frozen "if there is no valid
    signal")."""
    x, v, r = outage_run()
    on = drive(params(), x, v, r)
    assert not on.reacquired[:700].any() and on.reacquired[700] and not on.reacquired[701:].any()
    assert (on.quality[700:] == 4).all() and on.valid[700:].all()
    assert on.voted[700] == pytest.approx(7.1) and on.faded[700] == on.voted[700], "not faded"
    assert not on.miscompare.any()

    off = drive(params(reacquisition__enabled=False), x, v, r)
    assert not off.reacquired.any()
    assert (off.quality[700:] == 0).all()
    assert off.miscompare[-1].all() and (off.voted[699:] == off.voted[299]).all()


@req("R-D-21", "R-D-10", "R-D-20")
@pytest.mark.parametrize(
    "back",
    [
        (True, True, True, True),
        (False, True, False, False),  # one signal first: the others have no value yet
        (True, True, False, True),
    ],
)
@pytest.mark.parametrize("reset_then", [False, True])
def test_the_restarted_lane_is_a_new_voter_field_by_field(back, reset_then):
    """Three lanes: lane 0 re-acquires (after a confirmed split before its outage, which
    the restart forgets as a power cycle does); lane 1 has
    re-acquisition off; lane 2 a time longer than the outage. From the re-acquiring cycle
    on, lane 0's outputs and state equal a new bank's, the others those of their own
    one-lane runs."""
    n, k0, length = 900, 300, 60
    p0 = params(split__persistence_s=0.1)
    p1 = params(split__persistence_s=0.1, reacquisition__enabled=False)
    p2 = params(split__persistence_s=0.1, reacquisition__time_s=1.0)
    x, v, r = outage_run(n, k0, length)
    x[100:200, 2:] = (6.1, 6.15)  # two pairs apart: a split, confirmed until Reset
    k = k0 + length
    v[k:] = back
    if reset_then:
        r[k] = True
    xs, vs, rs = tile_lanes(x, v, r, 3)
    bank = VoterBank([p0, p1, p2])
    before = bank.run(xs[:k], vs[:k], rs[:k])
    assert before[-1].split_confirmed[0] and not before[-1].valid[0].any()

    fresh = VoterBank(p0)
    alone = [VoterBank(p) for p in (p1, p2)]
    for b, single in zip((1, 2), alone, strict=True):
        single.run(x[:k], v[:k], r[:k])
        assert_same_fields(single.state, bank.state.take([b]), ("lane", b, "before"))
    for j in range(k, n):
        out = bank.step(xs[j], vs[j], rs[j])
        new = fresh.step(x[j], v[j], r[j])
        assert out.reacquired.tolist() == [j == k, False, False], j
        # the new bank has no outage behind it: its first cycle says nothing restarted
        assert_same_fields(dataclasses.replace(lane(out, 0), reacquired=new.reacquired), new, j)
        assert_same_fields(bank.state.take([0]), fresh.state, j)
        for b, single in zip((1, 2), alone, strict=True):
            assert_same_fields(lane(out, b), single.step(x[j], v[j], r[j]), ("lane", b, j))
    assert not bank.state.split_confirmed[0]


@req("R-D-21", "R-D-20")
def test_an_outage_of_one_lane_restarts_that_lane_alone():
    """Lane 0 loses every signal, lane 1 none: lane 0 restarts, lane 1 goes on as its own
    one-lane run and never counts an outage."""
    x, v, _ = outage_run()
    calm = constant(len(x), SPREAD)
    xs = np.stack([x, calm], axis=1)
    vs = np.stack([v, np.ones_like(v)], axis=1)
    bank = VoterBank(params(), lanes=2)
    outs = bank.run(xs, vs, np.zeros((len(x), 2), bool))
    assert [k for k, o in enumerate(outs) if o.reacquired.any()] == [700]
    assert outs[700].reacquired.tolist() == [True, False]
    assert bank.state.outage.tolist() == [0, 0]
    alone = drive(params(), calm)
    for k, o in enumerate(outs):
        assert_same_fields(lane(o, 1), alone.outputs[k], k)
    assert (np.array([o.quality[0] for o in outs[700:]]) == 4).all()


@req("R-D-21", "R-D-9")
def test_an_outage_restarts_once_it_is_longer_than_the_time():
    """time_s 0.1 s at 100 Hz is 10 cycles: an outage of 10 cycles does not restart, one
    of 11 does (its count exceeds 10, the rule of every persistence); time_s 0 restarts
    after a single cycle with every signal invalid."""
    for time_s, length, restarts in ((0.1, 10, False), (0.1, 11, True), (0.0, 1, True)):
        p = params(reacquisition__time_s=time_s)
        x, v, r = outage_run(200, 50, length, shift=0.0)
        tr = drive(p, x, v, r)
        assert tr.reacquired.tolist() == [k == 50 + length and restarts for k in range(200)], (
            time_s,
            length,
        )


@req("R-D-21", "R-D-11")
def test_only_a_total_outage_counts_and_nan_is_invalid():
    """Three of four signals invalid for 4 s is no outage of the voter (the fourth votes
    on); four non-finite samples with input validity 1 are (R-D-11)."""
    x, v, r = outage_run()
    v[300:700, 0] = True
    x[300:700, 0] = SPREAD[0]
    tr = drive(params(), x, v, r)
    assert not tr.reacquired.any() and (tr.quality[303:700] == 1).all()

    x, v, r = outage_run()
    v[:] = True
    x[300:700] = np.nan
    tr = drive(params(), x, v, r)
    assert np.flatnonzero(tr.reacquired).tolist() == [700]


@req("R-D-21", "R-D-8")
def test_reset_during_an_outage_does_not_touch_its_count():
    """Reset counts no input validity: held in the middle of the outage, the cycle back
    still restarts; Reset in the first cycle back acts on the restarted voter."""
    x, v, r = outage_run()
    r[500:505] = True
    tr = drive(params(), x, v, r)
    assert np.flatnonzero(tr.reacquired).tolist() == [700]
    assert (tr.quality[700:] == 4).all()


@req("R-D-21", "R-D-19")
def test_a_snapshot_mid_outage_carries_the_count():
    """Restored mid-outage into a new bank, the count goes on (restart at the same cycle);
    restored into a bank with re-acquisition off, none happens (a config reload)."""
    x, v, r = outage_run()
    whole = drive(params(), x, v, r)
    bank = VoterBank(params())
    bank.run(x[:500], v[:500], r[:500])
    assert bank.state.outage.tolist() == [200]
    probe = VoterBank(params())
    probe.state = bank.state
    rest = probe.run(x[500:], v[500:], r[500:])
    for j, out in enumerate(rest):
        assert_same_fields(out, whole.outputs[500 + j], 500 + j)
    # restored at each cycle around the end of the outage, it goes on as the whole run
    states = []
    run = VoterBank(params())
    for k in range(705):
        run.step(x[k], v[k], r[k])
        states.append(run.state)
    for k in range(695, 703):
        probe = VoterBank(params())
        probe.state = states[k]
        for j in (k + 1, k + 2):
            assert_same_fields(probe.step(x[j], v[j], r[j]), whole.outputs[j], (k, j))
    off = VoterBank(params(reacquisition__enabled=False))
    off.state = bank.state
    assert not any(o.reacquired[0] for o in off.run(x[500:], v[500:], r[500:]))


@req("R-D-21")
def test_a_restart_is_one_reacquired_event():
    """The pipeline's events: one ``reacquired restarted`` for the variable in the cycle
    back, and nothing when the indication falls in the next cycle."""
    x, v, r = outage_run()
    bank = VoterBank(params())
    diff = FaultDiff(("AOA",))
    events = []
    for k in range(len(x)):
        events += diff.events(k * 0.01, bank.step(x[k], v[k], r[k]), [])
    restarts = [e for e in events if e.kind == "reacquired"]
    assert [(e.t, e.variable, e.signal, e.state) for e in restarts] == [
        (7.0, "AOA", None, "restarted")
    ]
    # the outage's flagged faults and lost validities come back as at power-on: cleared
    # and restored in that same cycle
    back = {(e.signal, e.kind, e.state) for e in events if e.t == 7.0}
    assert {(i, "valid", "restored") for i in (1, 2, 3, 4)} <= back
    assert {(i, "flagged", "cleared") for i in (1, 2, 3, 4)} <= back


def test_the_defaults_and_a_file_without_the_section():
    """Default on, 0.1 s (docs/voter.md says why); the section and its keys are optional."""
    data = mapping()
    del data["reacquisition"]
    p: Params = params_from_mapping(data)
    assert p.reacquisition.enabled and p.reacquisition.time_s == 0.1
    assert p.derived.reacquisition_cycles == 10
    data["reacquisition"] = {"time_s": 2}
    assert params_from_mapping(data).reacquisition == dataclasses.replace(
        p.reacquisition, time_s=2.0
    )
    assert params_from_mapping(p.to_mapping()) == p
