"""The encode fast path for many steps (gateway.canbus._fastpath.array_packer and the
encoders' ``encode_many``) against the per-frame encoders, byte for byte.

The array packer must pack what ``Message.encode(scaling=False)`` packs for every layout it
takes (random layouts of both byte orders, every message of every DBC in the repository)
and take every layout of integers it can; the output, status and CSV encoders of many steps
at once must give the bytes, clamp counts and rolling counters of the same steps encoded
one by one (random outputs with NaN, infinities, out-of-range values and qualities).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import cantools
import numpy as np
import pytest
from cantools.database.can import Message
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from kit import BENCH16_YAML, BENCH_YAML, ROOT
from test_decode_fastpath import _FLOAT_DBC, DBC_FILES, FUZZ, _db, layouts

from gateway.canbus import _fastpath
from gateway.canbus.codec import packer
from gateway.daemon.builder import load
from gateway.files.csvio import RowFormatter
from gateway.voter.roles import NOT_OUTPUTS, VOTER_ROLES

FIELDS = tuple(r.name for r in VOTER_ROLES if r.name not in NOT_OUTPUTS)
#: fewer examples where each builds two pipelines
FEW = settings(FUZZ, max_examples=max(10, FUZZ.max_examples // 5))
CONFIGS = [BENCH_YAML, BENCH16_YAML, *sorted((ROOT / "tests" / "fixtures" / "dbc").glob("*.yaml"))]


def _raw_range(message: Message, name: str) -> tuple[int, int]:
    sig = message.get_signal_by_name(name)
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _rows(message: Message, names: list[str], data: Any, n: int) -> np.ndarray:
    """n rows of raw values of ``names``, each signal anywhere in its bit width (both ends
    drawn often)."""
    cols = []
    for name in names:
        lo, hi = _raw_range(message, name)
        ends = st.sampled_from([lo, hi, 0 if lo <= 0 <= hi else lo])
        cols.append(data.draw(st.lists(st.one_of(ends, st.integers(lo, hi)), min_size=n,
                                       max_size=n)))  # fmt: skip
    return np.array(cols, np.int64).T.reshape(n, len(names))


def _check_packer(message: Message, names: list[str], const: dict[str, int], rows: np.ndarray
                  ) -> bool:  # fmt: skip
    """The packer of ``names`` equals Message.encode(scaling=False) on ``rows`` (False: none)."""
    fast = _fastpath.array_packer(message, names, const)
    if fast is None:
        return False
    got = fast([rows[:, j] for j in range(len(names))])
    assert got.shape == (len(rows), message.length) and got.dtype == np.uint8
    for i, row in enumerate(rows.tolist()):
        d = {**dict(zip(names, row, strict=True)), **const}
        assert got[i].tobytes() == message.encode(d, scaling=False, strict=False), (i, d)
    return True


@FUZZ
@given(layout=layouts(), data=st.data())
def test_array_packer_equals_cantools_on_random_layouts(layout: Any, data: Any) -> None:
    message, overlaps = layout
    every = [s.name for s in message.signals]
    picked = data.draw(st.lists(st.booleans(), min_size=len(every), max_size=len(every)))
    names = [n for n, p in zip(every, picked, strict=True) if p] or every[:1]
    const = {n: data.draw(st.integers(*_raw_range(message, n))) for n in every if n not in names}
    if any(s.length > 62 for s in message.signals):  # raws beyond int64: never packed
        assert _fastpath.array_packer(message, names, const) is None
        return
    rows = _rows(message, names, data, data.draw(st.integers(1, 20)))
    taken = _check_packer(message, names, const, rows)
    # every layout of integers it can take is taken
    assert taken or overlaps or message.length > 8, message.signals


@pytest.mark.parametrize("path", DBC_FILES, ids=lambda p: p.name)
def test_array_packer_equals_the_per_frame_packer_on_every_dbc_here(path: Any) -> None:
    """Every message of every DBC in the repository that it takes, all its signals or a part
    (the rest constant), on random raw values: the bytes of ``Message.encode`` and of the
    per-frame packer the encoders use (cantools' compiled codec where proven)."""
    db = _db(path)
    messages = [m for m in db.messages if m.signals and not m.is_container]
    taken = [
        m for m in messages if _fastpath.array_packer(m, [s.name for s in m.signals], {})
    ]  # fmt: skip
    for m in messages:
        if m.is_multiplexed() or any(s.is_float for s in m.signals) or m.length > 8:
            assert m not in taken

    @FUZZ
    @given(data=st.data())
    def check(data: Any) -> None:
        message = data.draw(st.sampled_from(taken))
        every = [s.name for s in message.signals]
        names = every
        if data.draw(st.booleans()):
            names = data.draw(st.lists(st.sampled_from(every), min_size=1, unique=True))
        const = {n: data.draw(st.integers(*_raw_range(message, n))) for n in every
                 if n not in names}  # fmt: skip
        rows = _rows(message, names, data, data.draw(st.integers(1, 8)))
        assert _check_packer(message, names, const, rows)
        pack = packer(message)
        fast = _fastpath.array_packer(message, names, const)
        assert fast is not None
        got = fast([rows[:, j] for j in range(len(names))])
        for i, row in enumerate(rows.tolist()):
            assert got[i].tobytes() == pack({**dict(zip(names, row, strict=True)), **const})

    if taken:
        check()


def test_what_the_array_packer_does_not_take() -> None:
    db = cantools.database.load_string(_FLOAT_DBC, database_format="dbc")
    f32, plain = db.get_message_by_name("F32"), db.get_message_by_name("PLAIN")
    assert _fastpath.array_packer(f32, ["F_Value", "F_Valid"], {}) is None
    assert _fastpath.array_packer(plain, ["P_Value", "P_Valid"], {}) is not None
    # every signal once, named or constant
    assert _fastpath.array_packer(plain, ["P_Value"], {}) is None
    assert _fastpath.array_packer(plain, ["P_Value"], {"P_Value": 0, "P_Valid": 1}) is None
    assert _fastpath.array_packer(plain, ["P_Value", "P_Value"], {"P_Valid": 1}) is None
    mux = _db(ROOT / "tests" / "fixtures" / "dbc" / "multiplex_2.dbc").messages[0]
    assert _fastpath.array_packer(mux, [s.name for s in mux.signals], {}) is None


def test_a_probe_that_differs_keeps_the_per_frame_packer(monkeypatch: pytest.MonkeyPatch) -> None:
    db = cantools.database.load_string(_FLOAT_DBC, database_format="dbc")
    plain = db.get_message_by_name("PLAIN")
    real = Message.encode

    def off_by_one(self: Message, data: Any, *a: Any, **k: Any) -> bytes:
        out = bytearray(real(self, data, *a, **k))
        out[-1] ^= 1
        return bytes(out)

    monkeypatch.setattr(Message, "encode", off_by_one)
    assert _fastpath.array_packer(plain, ["P_Value", "P_Valid"], {}) is None


# ------------------------------------------------------------------ many steps at once


def _outputs(n: int, v: int, data: Any) -> SimpleNamespace:
    """n steps of random voter outputs of v variables: values anywhere (NaN, inf, huge),
    qualities out of 0..4 too, random bits."""
    floats = st.one_of(
        st.floats(-1e3, 1e3),
        st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, -1e300]),
        st.floats(allow_nan=True, allow_infinity=True),
    )
    voted = data.draw(hnp.arrays(np.float64, (n, v), elements=floats))
    faded = np.where(data.draw(hnp.arrays(bool, (n, v))), voted, 0.5 * voted)
    out: dict[str, Any] = {"voted": voted, "faded": faded}
    out["quality"] = data.draw(hnp.arrays(np.int64, (n, v), elements=st.integers(-2, 12)))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    for name in FIELDS:
        if name in out:
            continue
        lanes = next(r for r in VOTER_ROLES if r.name == name).lanes
        out[name] = rng.random((n, v, 4) if lanes else (n, v)) < 0.3
    return SimpleNamespace(**out)


def _step(o: SimpleNamespace, k: int) -> SimpleNamespace:
    return SimpleNamespace(**{name: a[k] for name, a in vars(o).items()})


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: p.name)
def test_outputs_of_many_steps_encode_as_step_by_step(config: Any) -> None:
    """``Pipeline.encode_many`` over random steps, in several calls, against the encoder
    step by step: the same payloads, clamp counts and rolling counter (a NaN takes the
    newest raw value before it, across calls too)."""
    gw = load(config)

    @FEW
    @given(data=st.data())
    def check(data: Any) -> None:
        one, many = load(config).pipeline, load(config).pipeline
        v = len(one.names)
        for _ in range(data.draw(st.integers(1, 3))):
            n = data.draw(st.integers(1, 12))
            o = _outputs(n, v, data)
            reset = data.draw(hnp.arrays(bool, (n, v)))
            with np.errstate(over="ignore"):  # 1e300 / a scale: clamped as step by step
                got = many.encode_many(o, reset)
            for k in range(n):
                before = one._outputs.clamped
                with np.errstate(over="ignore"):
                    frames = one._outputs.encode(_step(o, k), reset[k])
                one.stats.out_of_range_encode += one._outputs.clamped - before
                for j, f in enumerate(frames):
                    assert got[j][k].tobytes() == bytes(f.data), (k, j)
            assert many.stats.out_of_range_encode == one.stats.out_of_range_encode
            assert many._outputs.counter == one._outputs.counter

    check()
    assert gw.pipeline._outputs.plans


@pytest.mark.parametrize("config", [BENCH_YAML, BENCH16_YAML], ids=lambda p: p.name)
def test_status_frames_of_many_steps_encode_as_one_by_one(config: Any) -> None:
    gw = load(config)
    encoders = gw.pipeline.status_encoders
    assert encoders and all(e._array_built is False for e in encoders)
    roles = sorted({f[0] for e in encoders for f in e.fields})

    @FUZZ
    @given(values=st.lists(st.fixed_dictionaries(
        {r: st.one_of(st.integers(-5, 70000), st.integers(-(2**40), 2**40)) for r in roles}),
        max_size=10))  # fmt: skip
    def check(values: list[dict[str, int]]) -> None:
        for enc in encoders:
            got = enc.encode_many(values)
            assert got.shape == (len(values), enc.message.length)
            for k, vals in enumerate(values):
                assert got[k].tobytes() == bytes(enc.encode(vals).data)

    check()
    assert all(e._array is not None for e in encoders)  # the array path was the one proven


@FUZZ
@given(data=st.data())
def test_csv_rows_of_many_steps_are_those_of_each_step(data: Any) -> None:
    n, v = data.draw(st.integers(0, 9)), data.draw(st.integers(1, 5))
    o = _outputs(n, v, data)
    t = data.draw(st.lists(st.floats(-1e9, 1e9), min_size=n, max_size=n))
    rows = RowFormatter()
    got = rows.rows_many(t, o)
    want = ["".join(rows.rows(t[k], _step(o, k))[lane] for k in range(n)) for lane in range(v)]
    assert got == want
