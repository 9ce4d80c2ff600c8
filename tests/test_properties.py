"""Properties of the voter's outputs on generated fault scenarios (Hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import params_and_scenarios

from gateway.voter import VoterBank

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _run(p, sc):
    bank = VoterBank(p)
    return bank, bank.run(sc.values, sc.validities, sc.resets)


@pytest.mark.req("R-2-1", "R-2.5-1", "R-2.5-3", "R-2.5-4")
@SETTINGS
@given(params_and_scenarios(n_cycles=300))
def test_voted_within_used_signals_and_quality_counts_them(case):
    p, sc = case
    bank = VoterBank(p)
    for k in range(sc.n):
        o = bank.step([sc.values[k]], [sc.validities[k]], [sc.resets[k]])
        used = o.used[0]
        q = int(o.quality[0])
        assert q == int(used.sum()), f"cycle {k}: quality {q} but {used.sum()} signals used"
        assert 0 <= q <= 4
        assert not (used & ~o.valid[0]).any(), f"cycle {k}: an invalid signal was used"
        assert not (used & o.inst[0]).any(), f"cycle {k}: a signal out by inst. miscompare was used"
        if q >= 3:
            # the values the bank voted with: the held sample, or the last one while osc_possible
            vv = bank.state.vote_value[0]
            assert vv[used].min() <= o.voted[0] <= vv[used].max(), f"cycle {k}"


@pytest.mark.req("R-2.1-2")
@SETTINGS
@given(params_and_scenarios(n_cycles=300))
def test_outputs_always_finite(case):
    p, sc = case
    _, outs = _run(p, sc)
    for k, o in enumerate(outs):
        assert np.isfinite(o.voted).all() and np.isfinite(o.faded).all(), f"cycle {k}"


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(
                st.one_of(
                    st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.sampled_from([0.0, 10.0, -10.0, 1e300, -1e300]),
                ),
                min_size=4,
                max_size=4,
            ),
            st.lists(st.booleans(), min_size=4, max_size=4),
            st.booleans(),
        ),
        min_size=1,
        max_size=120,
    )
)
@pytest.mark.req("R-2.1-2", "R-D-11")
def test_finite_for_any_input_at_all(rows):
    from kit.voter import params

    bank = VoterBank(params())
    for k, (x, v, r) in enumerate(rows):
        o = bank.step([x], [v], [r])
        assert np.isfinite(o.voted[0]) and np.isfinite(o.faded[0]), f"cycle {k}: {x}"
        assert 0 <= o.quality[0] <= 4


@pytest.mark.req("R-2.4-4", "R-D-8", "R-D-13", "R-2.6-5")
@SETTINGS
@given(params_and_scenarios(n_cycles=200))
def test_reset_restores_every_validity_but_flagged(case):
    p, sc = case
    _, outs = _run(p, sc)
    for k, o in enumerate(outs):
        if sc.resets[k]:
            # a split still standing is suspected again (R-D-13), never confirmed while
            # Reset is 1, whatever its persistence (2.3.5)
            assert not o.split_confirmed[0], f"cycle {k}"
            assert (o.valid[0] | o.flagged[0]).all(), f"cycle {k}"
            assert not o.inst[0].any()
            assert o.faded[0] == o.voted[0]
