"""The Python API of the voter: what VoterBank.step and run accept, and what they refuse.

A voter that reshapes whatever it gets, or reads the string "0" as a valid
signal or a Reset, defeats the validity bits it exists to honour; and the
voter package must stay pure numpy (no YAML, CAN or clock inside).
"""

from __future__ import annotations

import ast
import math
import subprocess
import sys

import numpy as np
import pytest
from kit.paths import ROOT
from kit.voter import params

from gateway.voter import VoterBank

BASE = [3.4, 3.2, 3.0, 2.9]
OK = [True] * 4


@pytest.mark.req("R-D-18")
def test_transposed_input_to_a_two_lane_bank_is_refused():
    bank = VoterBank(params(), lanes=2)
    with pytest.raises(ValueError, match=r"values must have shape \(2, 4\).*got \(4, 2\)"):
        bank.step(np.ones((4, 2)), np.ones((4, 2), bool), np.zeros(2, bool))
    with pytest.raises(ValueError, match=r"validities must have shape \(2, 4\)"):
        bank.step(np.ones((2, 4)), np.ones((4, 2), bool), np.zeros(2, bool))
    with pytest.raises(ValueError, match=r"reset must have shape \(2,\)"):
        bank.step(np.ones((2, 4)), np.ones((2, 4), bool), np.zeros(4, bool))


@pytest.mark.req("R-D-18")
def test_one_lane_bank_refuses_two_by_two():
    bank = VoterBank(params())
    with pytest.raises(ValueError, match=r"\(1, 4\) \(lanes x signals\) or \(4,\).*got \(2, 2\)"):
        bank.step(np.ones((2, 2)), OK, False)
    with pytest.raises(ValueError, match=r"validities must have shape"):
        bank.step(BASE, np.ones((2, 2), bool), False)


@pytest.mark.req("R-D-18", "R-2.1-1")
@pytest.mark.parametrize("bad", ["0", "1", math.nan, 2, -1, 0.5, None, "no"])
def test_validity_that_is_not_0_1_or_boolean_is_refused(bad):
    bank = VoterBank(params())
    with pytest.raises(ValueError, match=r"validities must be 0/1 or booleans, got"):
        bank.step(BASE, [bad, True, True, True], False)


@pytest.mark.req("R-D-18", "R-2.1-1")
@pytest.mark.parametrize("bad", ["0", "no", "yes", math.nan, 2, -1, 0.5, None])
def test_reset_that_is_not_0_1_or_boolean_is_refused(bad):
    bank = VoterBank(params())
    with pytest.raises(ValueError, match=r"reset must be 0/1 or booleans, got"):
        bank.step(BASE, OK, bad)


@pytest.mark.req("R-D-18")
def test_error_names_the_callers_own_value():
    bank = VoterBank(params())
    with pytest.raises(ValueError, match=r"got '0' \(str\)"):
        bank.step(BASE, ["0", 1, 1, 1], 0)
    with pytest.raises(ValueError, match=r"values must be real numbers, got '4' \(str\)"):
        bank.step([1, 2, 3, "4"], OK, 0)
    with pytest.raises(ValueError, match=r"got a ragged sequence"):
        bank.step([[1, 2], [3]], OK, 0)


@pytest.mark.req("R-D-18")
def test_refused_input_changes_nothing():
    """A refused cycle is not half-run: the next good cycle gives what it would have."""
    a, b = VoterBank(params()), VoterBank(params())
    for _ in range(5):
        a.step(BASE, OK, False)
        b.step(BASE, OK, False)
    with pytest.raises(ValueError):
        a.step(BASE, [1, 1, 1, 2], False)
    oa, ob = a.step(BASE, OK, False), b.step(BASE, OK, False)
    for name in oa.__dataclass_fields__:
        assert (getattr(oa, name) == getattr(ob, name)).all(), name


@pytest.mark.req("R-D-18", "R-2.1-1")
def test_accepted_forms_vote_alike():
    """Booleans, 0/1 ints and floats, numpy scalars, lists and a one-lane (4,) shape."""
    forms = [
        (np.array([BASE]), np.ones((1, 4), bool), np.zeros(1, bool)),
        (BASE, [1, 1, 1, 1], 0),
        ([BASE], [[True, 1, 1.0, np.True_]], [np.False_]),
        (np.array(BASE, dtype=np.float32), np.ones(4, dtype=np.int8), False),
        (np.array(BASE, dtype=object), np.array([1, True, 1.0, 1], dtype=object), 0),
    ]
    results = []
    for x, v, r in forms:
        bank = VoterBank(params())
        bank.step(x, v, r)
        out = bank.step(x, v, r)
        results.append((float(out.voted[0]), int(out.quality[0])))
    assert results[0] == (pytest.approx(3.1), 4)
    assert all(r[1] == 4 and r[0] == pytest.approx(3.1, abs=1e-6) for r in results)


@pytest.mark.req("R-D-18")
def test_validity_zero_as_int_is_invalid():
    bank = VoterBank(params(flagged__window_cycles=1, flagged__min_valid_cycles=1))
    out = bank.step(BASE, [0, 1, 1, 1], 0)
    assert out.flagged[0, 0] and out.quality[0] == 3


@pytest.mark.req("R-D-18")
def test_reset_of_one_is_a_reset():
    bank = VoterBank(params(range__persistence_s=0.0, consolidation__healing_s=100.0))
    bank.step([12.0, 3.2, 3.0, 2.9], OK, 0)
    out = bank.step([12.0, 3.2, 3.0, 2.9], OK, 0)
    assert not out.valid[0, 0]
    out = bank.step(BASE, OK, 1)
    assert out.valid[0].all()


@pytest.mark.req("R-D-18")
def test_run_checks_shapes_once_for_the_whole_run():
    one, two = VoterBank(params()), VoterBank(params(), lanes=2)
    outs = one.run(np.tile(BASE, (5, 1)), np.ones((5, 4), bool), np.zeros(5, bool))
    assert len(outs) == 5 and outs[-1].quality[0] == 4
    assert len(one.run(np.tile(BASE, (3, 1, 1)), np.ones((3, 1, 4)), np.zeros((3, 1)))) == 3
    with pytest.raises(ValueError, match=r"validities must have shape \(5, 1, 4\).*got \(4, 4\)"):
        one.run(np.tile(BASE, (5, 1)), np.ones((4, 4), bool), np.zeros(5, bool))
    with pytest.raises(ValueError, match=r"reset must have shape \(5, 1\).*got \(4,\)"):
        one.run(np.tile(BASE, (5, 1)), np.ones((5, 4), bool), np.zeros(4, bool))
    with pytest.raises(ValueError, match=r"values must have shape \(n, 2, 4\).*got \(5, 4\)"):
        two.run(np.tile(BASE, (5, 1)), np.ones((5, 4)), np.zeros(5))
    with pytest.raises(ValueError, match=r"reset must be 0/1 or booleans, got 'no'"):
        one.run(np.tile(BASE, (2, 1)), np.ones((2, 4)), ["no", 0])


# -- the exact text of a refusal (R-D-18: one line naming the input, the shape or the value) --

ONE = "(1, 4) (lanes x signals) or (4,) (signals)"
RAGGED = [[1, 2], [3]]


def _refusal(call, *args) -> str:
    with pytest.raises(ValueError) as err:
        call(*args)
    return str(err.value)


@pytest.mark.req("R-D-18")
def test_ragged_input_is_refused_naming_the_input_and_the_shapes_it_may_have():
    """A ragged nesting is no shape at all: the error names the input (values, validities or
    reset) and every shape the bank documents for it, in step and in run."""
    one, two = VoterBank(params()), VoterBank(params(), lanes=2)
    z2 = np.zeros(2, bool)
    assert _refusal(one.step, RAGGED, OK, 0) == (
        f"values must have shape {ONE}, got a ragged sequence"
    )
    assert _refusal(one.step, BASE, RAGGED, 0) == (
        f"validities must have shape {ONE}, got a ragged sequence"
    )
    assert _refusal(one.step, BASE, OK, [[0], [0, 1]]) == (
        "reset must have shape (1,) (lanes) or () (one lane), got a ragged sequence"
    )
    assert _refusal(two.step, [BASE, [1.0]], np.ones((2, 4), bool), z2) == (
        "values must have shape (2, 4) (lanes x signals), got a ragged sequence"
    )
    assert _refusal(two.step, np.ones((2, 4)), [OK, [True]], z2) == (
        "validities must have shape (2, 4) (lanes x signals), got a ragged sequence"
    )
    assert _refusal(two.step, np.ones((2, 4)), np.ones((2, 4), bool), [[0], [0, 1]]) == (
        "reset must have shape (2,) (lanes), got a ragged sequence"
    )
    x, v = np.tile(BASE, (3, 1)), np.ones((3, 4), bool)
    assert _refusal(one.run, [BASE, BASE, [1.0]], v, np.zeros(3)) == (
        "values must have shape (n, 1, 4) (cycles x lanes x signals) or (n, 4) (cycles x signals),"
        " got a ragged sequence"
    )
    assert _refusal(one.run, x, [OK, OK, [True]], np.zeros(3)) == (
        "validities must have shape (3, 1, 4) (cycles x lanes x signals) or (3, 4) (cycles x"
        " signals), got a ragged sequence"
    )
    assert _refusal(one.run, x, v, [[0], [0], [0, 1]]) == (
        "reset must have shape (3, 1) (cycles x lanes) or (3,) (cycles), got a ragged sequence"
    )


@pytest.mark.req("R-D-18")
@pytest.mark.parametrize(
    ("bad", "shown"),
    [
        (np.str_("x"), "'x' (str)"),
        (np.complex128(1j), "1j (complex)"),
        (np.bytes_(b"1"), "b'1' (bytes)"),
        (None, "None (NoneType)"),
        ("1", "'1' (str)"),
    ],
)
def test_a_numpy_scalar_that_is_no_real_number_is_named_as_its_python_value(bad, shown):
    """The error names the caller's element by its value and type, a numpy scalar as the
    Python value it holds (``'x' (str)``, not ``np.str_('x')``), in any of the three inputs."""
    bank = VoterBank(params())
    row = np.array([1.0, bad, None, 2.0], dtype=object)  # the first bad element is named
    assert _refusal(bank.step, row, OK, 0) == f"values must be real numbers, got {shown}"
    assert _refusal(bank.step, BASE, row, 0) == f"validities must be 0/1 or booleans, got {shown}"
    assert _refusal(bank.step, BASE, OK, np.array(bad, dtype=object)) == (
        f"reset must be 0/1 or booleans, got {shown}"
    )


@pytest.mark.req("R-D-18")
@pytest.mark.parametrize(
    "bad",
    [
        np.array([1, 2, 3, 1], "datetime64[ns]"),
        np.array([1, 2, 3, 1], "datetime64[D]"),
        np.array([1, 2, 3, 1], "timedelta64[ns]"),
        np.array([3, 2, 1, 3], "timedelta64[s]"),
    ],
    ids=["datetime-ns", "datetime-D", "timedelta-ns", "timedelta-s"],
)
def test_date_times_and_durations_are_refused_naming_the_first_element_never_as_a_number(bad):
    """A date-time or a duration is no real number, though numpy makes a timedelta64 an
    integer and the .item() of a [ns] one is a bare int: refused in every input, and the
    error names its first element (numpy's form or the Python value it holds), never some
    internal placeholder and never as a number ("got 1 (int)" would name an allowed 0/1)."""
    bank = VoterBank(params())
    first = bad.flat[0]
    for name, what, args in [
        ("values", "real numbers", (bad, OK, 0)),
        ("validities", "0/1 or booleans", (BASE, bad, 0)),
        ("reset", "0/1 or booleans", (BASE, OK, bad[:1])),
    ]:
        msg = _refusal(bank.step, *args)
        head = f"{name} must be {what}, got "
        assert msg.startswith(head) and "\n" not in msg, msg
        shown = msg[len(head) :]
        assert shown.startswith((repr(first), repr(first.item()) + " ")), msg
        assert not msg.endswith(("(int)", "(float)", "(bool)")), msg
        assert "time" in shown or "date" in shown, msg


# -- the voter stays pure ---------------------------------------------------------------

#: what gateway/voter/ may import besides itself and numpy: pure standard library
_STDLIB_OK = {"__future__", "math", "dataclasses", "typing", "collections"}


def test_voter_imports_only_itself_numpy_and_pure_stdlib():
    for path in sorted((ROOT / "gateway" / "voter").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0, f"{path.name}: relative import"
                names = [node.module or ""]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                ok = top == "numpy" or top in _STDLIB_OK or name.startswith("gateway.voter")
                assert ok, f"{path.name}:{node.lineno} imports {name}"


def test_importing_the_voter_loads_no_yaml_can_or_other_gateway_module():
    code = (
        "import sys, gateway.voter\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('yaml', 'can', 'cantools')"
        " or (m.startswith('gateway.') and not m.startswith('gateway.voter')))\n"
        "print(','.join(bad))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == ""
