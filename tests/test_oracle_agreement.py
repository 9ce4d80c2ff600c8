"""The lane-batched numpy bank against the scalar oracle, bit for bit.

Every output field of every lane is compared with ``==`` in every cycle, on
Hypothesis fault scenarios (tests/strategies.py). Both implementations follow
docs/voter.md literally, so any difference is a bug in one of them or a point
the doc leaves open; the failure message names the cycle, the lane and the
field with both values.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from oracle import SCALAR_KEYS, SIGNAL_KEYS, OracleVoter
from strategies import Scenario, params, params_and_scenarios, scenarios

from gateway.voter.params import Params

voter = pytest.importorskip("gateway.voter", reason="the numpy bank is not written yet")
VoterBank = getattr(voter, "VoterBank", None)
if VoterBank is None:  # the package exists but does not export the bank yet
    pytest.skip("gateway.voter does not export VoterBank yet", allow_module_level=True)

N_CYCLES = 400
COMMON = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _bank_inputs(lanes: Sequence[Scenario], k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cycle ``k`` of every lane's scenario as the bank's (B, 4), (B, 4), (B,) arrays."""
    values = np.array([sc.values[k] for sc in lanes], dtype=np.float64)
    validities = np.array([sc.validities[k] for sc in lanes], dtype=bool)
    reset = np.array([sc.resets[k] for sc in lanes], dtype=bool)
    return values, validities, reset


def _py(v: Any) -> Any:
    """A numpy scalar as the Python value the oracle returns (float, int or bool)."""
    return v.item() if hasattr(v, "item") else v


def assert_lane_equal(out: Any, lane: int, want: dict[str, object], k: int) -> None:
    """Every field of one lane of the bank's output equals the oracle's, exactly."""
    for key in SCALAR_KEYS:
        got = _py(getattr(out, key)[lane])
        exp = want[key]
        assert got == exp, f"cycle {k}, lane {lane}, field {key}: bank={got!r} oracle={exp!r}"
    for key in SIGNAL_KEYS:
        row = getattr(out, key)[lane]
        exp_row = want[key]
        assert isinstance(exp_row, list)
        for i in range(4):
            got = bool(row[i])
            assert got == exp_row[i], (
                f"cycle {k}, lane {lane}, field {key}[{i + 1}]: bank={got!r} oracle={exp_row[i]!r}"
            )


def run_and_compare(
    bank: Any, oracles: Sequence[OracleVoter], lanes: Sequence[Scenario], start: int, stop: int
) -> list[list[dict[str, object]]]:
    """Cycles ``start..stop-1`` through the bank and each lane's oracle; the oracle outputs."""
    history: list[list[dict[str, object]]] = []
    for k in range(start, stop):
        out = bank.step(*_bank_inputs(lanes, k))
        row = []
        for b, (o, sc) in enumerate(zip(oracles, lanes, strict=True)):
            want = o.step(sc.values[k], sc.validities[k], sc.resets[k])
            assert_lane_equal(out, b, want, k)
            row.append(want)
        history.append(row)
    return history


def _note_lane(b: int, p: Params, sc: Scenario) -> None:
    note(f"lane {b}: params {p.to_mapping()}")
    note(f"lane {b}: faults {sc.faults}, resets at {[k for k, r in enumerate(sc.resets) if r]}")


@settings(COMMON, max_examples=200)
@given(params_and_scenarios(n_cycles=N_CYCLES))
def test_single_lane_agrees(ps: tuple[Params, Scenario]) -> None:
    """(a) B = 1."""
    p, sc = ps
    _note_lane(0, p, sc)
    run_and_compare(VoterBank(p, lanes=1), [OracleVoter(p)], [sc], 0, sc.n)


@st.composite
def mixed_lanes(draw: st.DrawFn, max_lanes: int = 4) -> tuple[list[Params], list[Scenario]]:
    """2..max_lanes lanes, each with its own parameter set and scenario."""
    n = draw(st.integers(2, max_lanes))
    ps = [draw(params()) for _ in range(n)]
    return ps, [draw(scenarios(n_cycles=N_CYCLES, params=p)) for p in ps]


@settings(COMMON, max_examples=60)
@given(mixed_lanes())
def test_mixed_lanes_agree(lanes: tuple[list[Params], list[Scenario]]) -> None:
    """(b) B > 1 lanes with a parameter set per lane, each against its own oracle."""
    ps, scs = lanes
    for b, (p, sc) in enumerate(zip(ps, scs, strict=True)):
        _note_lane(b, p, sc)
    bank = VoterBank(ps)
    run_and_compare(bank, [OracleVoter(p) for p in ps], scs, 0, N_CYCLES)


@settings(COMMON, max_examples=30)
@given(st.data())
def test_shared_params_many_lanes_agree(data: st.DataObject) -> None:
    """(b') one parameter set broadcast to B lanes, a different scenario in each."""
    p = data.draw(params())
    n = data.draw(st.integers(2, 5))
    scs = [data.draw(scenarios(n_cycles=N_CYCLES, params=p)) for _ in range(n)]
    for b, sc in enumerate(scs):
        _note_lane(b, p, sc)
    bank = VoterBank(p, lanes=n)
    run_and_compare(bank, [OracleVoter(p) for _ in range(n)], scs, 0, N_CYCLES)


@settings(COMMON, max_examples=40)
@given(mixed_lanes(max_lanes=3), st.integers(1, N_CYCLES - 1))
def test_state_round_trip(lanes: tuple[list[Params], list[Scenario]], cut: int) -> None:
    """(c) a snapshot taken mid-run and restored gives the same continuation."""
    ps, scs = lanes
    for b, (p, sc) in enumerate(zip(ps, scs, strict=True)):
        _note_lane(b, p, sc)
    note(f"snapshot after cycle {cut - 1}")
    bank = VoterBank(ps)
    oracles = [OracleVoter(p) for p in ps]
    run_and_compare(bank, oracles, scs, 0, cut)
    snapshot = bank.state
    twins = copy.deepcopy(oracles)
    run_and_compare(bank, oracles, scs, cut, N_CYCLES)  # must not alter the snapshot
    bank.state = snapshot
    run_and_compare(bank, twins, scs, cut, N_CYCLES)
