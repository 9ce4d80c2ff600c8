"""The input decode fast path (gateway.canbus._fastpath.signal_unpacker) against cantools' decode.

The fast path must be cantools' ``Message.decode`` (numbers, no choices) for every
layout it takes, and must not take any other: random layouts of both byte orders
and random payloads, every message of every DBC in the repository, each layout it
does not cover, and the pipeline built on it (the same samples and the same counted
bad frames as a pipeline on cantools' decode alone).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest
from cantools.database.can import Message, Signal
from cantools.database.conversion import BaseConversion
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit import BENCH16_YAML, BENCH_YAML, ROOT

from gateway.canbus import _fastpath
from gateway.canbus.codec import values_decoder
from gateway.canbus.dbc import load_config_dbc, load_dbc
from gateway.core.pipeline import Pipeline
from gateway.files.config import load_config

DBC_FILES = sorted([*(ROOT / "tests" / "fixtures").rglob("*.dbc"), *(ROOT / "dbc").glob("*.dbc")])
FIXTURE_CONFIGS = [
    BENCH_YAML,
    BENCH16_YAML,
    *sorted((ROOT / "tests" / "fixtures" / "dbc").glob("*.yaml")),
]
EXAMPLES = int(os.environ.get("QUADVOTE_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _db(path: Path) -> Any:
    try:
        return load_dbc(path)
    except Exception:  # vw_mqb.dbc: overlapping signals, loaded as its config says
        return load_dbc(path, strict=False)


def _same(got: Any, want: Any) -> bool:
    """The same values of the same types (1 and 1.0 differ: a CSV shows them apart)."""
    return len(got) == len(want) and all(
        type(a) is type(b) and a == b for a, b in zip(got, want, strict=True)
    )


def _reference(message: Message, names: Any) -> Any:
    return _fastpath._cantools_values(message, names)


# ------------------------------------------------------------------ random layouts


def _bits(sig: Signal) -> set[tuple[int, int]]:
    """The (byte, bit) cells a signal occupies."""
    if sig.byte_order == "little_endian":
        return {(k // 8, k % 8) for k in range(sig.start, sig.start + sig.length)}
    msb = 8 * (sig.start // 8) + (7 - sig.start % 8)
    return {(p // 8, 7 - p % 8) for p in range(msb, msb + sig.length)}


CONVERSIONS = st.one_of(
    st.just((1, 0)),
    st.tuples(st.integers(-10, 10).filter(bool), st.integers(-1000, 1000)),
    st.tuples(
        st.sampled_from([0.1, 0.01, 1 / 3, 0.5, 1.0, 2.5, -0.125, 1e-5]),
        st.sampled_from([0, 0.0, -40, -40.5, 273.15, 1e3]),
    ),
)


@st.composite
def layouts(draw: st.DrawFn) -> tuple[Message, bool]:
    """A message of random integer signals (either byte order, signed or not, any scale,
    offset and choices) and whether they overlap (then cantools cannot decode it)."""
    length = draw(st.sampled_from([1, 2, 3, 4, 5, 6, 7, 8, 8, 8, 12, 16, 32, 64]))
    width = 8 * length
    overlap_ok = draw(st.booleans().map(lambda b: b and draw(st.booleans())))
    used: set[tuple[int, int]] = set()
    signals = []
    overlaps = False
    for k in range(draw(st.integers(1, 6))):
        n = draw(st.integers(1, min(64, width)))
        big = draw(st.booleans())
        first = draw(st.integers(0, width - n))  # the LSB (Intel) or MSB (Motorola) position
        start = 8 * (first // 8) + (7 - first % 8) if big else first
        scale, offset = draw(CONVERSIONS)
        choices = {0: "zero", 1: "one"} if draw(st.booleans()) else None
        conversion = BaseConversion.factory(scale=scale, offset=offset, choices=choices)
        sig = Signal(
            f"S{k}",
            start,
            n,
            byte_order="big_endian" if big else "little_endian",
            is_signed=draw(st.booleans()),
            conversion=conversion,
        )
        cells = _bits(sig)
        if cells & used:
            if not overlap_ok:
                continue
            overlaps = True
        used |= cells
        signals.append(sig)
    return Message(0x100, "M", length, signals, strict=False), overlaps


@FUZZ
@given(layout=layouts(), data=st.data())
def test_fast_decode_equals_cantools_on_random_layouts(layout: Any, data: Any) -> None:
    message, overlaps = layout
    names = [s.name for s in message.signals]
    names = data.draw(st.lists(st.sampled_from(names), min_size=1, unique=True))
    decode, fast = values_decoder(message, names)
    # the layouts the fast path covers are all taken: integer signals that do not
    # overlap (overlapping ones may make cantools' unpacking fail on every payload)
    assert fast or overlaps, message.signals
    slow = _reference(message, names)
    for payload in data.draw(
        st.lists(st.binary(min_size=message.length, max_size=message.length), min_size=1)
    ):
        try:
            want = slow(payload)
        except cantools.database.DecodeError:
            with pytest.raises(cantools.database.DecodeError):
                decode(payload)
            continue
        got = decode(payload)
        assert _same(got, want), (payload.hex(), got, want)


# ------------------------------------------------------------------ every DBC here


@pytest.mark.parametrize("path", DBC_FILES, ids=lambda p: p.name)
def test_fast_decode_equals_cantools_on_every_dbc_here(path: Path) -> None:
    """Every message of every DBC in the repository, all its signals and random subsets of
    them, on random payloads: the decoder equals cantools' decode, fast or not."""
    db = _db(path)
    messages = [m for m in db.messages if m.signals and not m.is_container]
    decoders = {m.name: values_decoder(m, [s.name for s in m.signals]) for m in messages}

    @FUZZ
    @given(data=st.data())
    def check(data: Any) -> None:
        message = data.draw(st.sampled_from(messages))
        names = [s.name for s in message.signals]
        if data.draw(st.booleans()):
            decode, _ = decoders[message.name]
        else:
            names = data.draw(st.lists(st.sampled_from(names), min_size=1, unique=True))
            decode, _ = values_decoder(message, names)
        payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
        try:
            want = _reference(message, names)(payload)
        except cantools.database.DecodeError:
            with pytest.raises(cantools.database.DecodeError):
                decode(payload)
            return
        assert _same(decode(payload), want), (message.name, payload.hex())

    check()
    fast = [name for name, (_, is_fast) in decoders.items() if is_fast]
    multiplexed = {m.name for m in messages if m.is_multiplexed()}
    assert not set(fast) & multiplexed
    if path.name != "multiplex_2.dbc":  # every message of it is multiplexed
        assert fast, f"{path.name}: no message on the fast path"


# ------------------------------------------------------------------ what falls back

_FLOAT_DBC = """VERSION ""

BU_: GW

BO_ 256 F32: 8 GW
 SG_ F_Value : 0|32@1- (1,0) [0|0] "" GW
 SG_ F_Valid : 32|1@1+ (1,0) [0|1] "" GW

BO_ 257 PLAIN: 8 GW
 SG_ P_Value : 0|16@1- (0.1,0) [-3276.8|3276.7] "" GW
 SG_ P_Valid : 16|1@1+ (1,0) [0|1] "" GW

SIG_VALTYPE_ 256 F_Value : 1;
"""


def test_a_float_signal_falls_back_to_cantools() -> None:
    db = cantools.database.load_string(_FLOAT_DBC, database_format="dbc")
    f32, plain = db.get_message_by_name("F32"), db.get_message_by_name("PLAIN")
    assert values_decoder(plain, ["P_Value", "P_Valid"])[1]
    decode, fast = values_decoder(f32, ["F_Value", "F_Valid"])
    assert not fast
    # ... even when only the integer signal beside it is asked for? no: that one is covered
    assert values_decoder(f32, ["F_Valid"])[1]
    payload = f32.encode({"F_Value": 2.5, "F_Valid": 1})
    assert decode(payload) == [2.5, 1]


def test_multiplexed_messages_fall_back_and_give_none_for_signals_not_carried() -> None:
    db = load_dbc(ROOT / "tests" / "fixtures" / "dbc" / "multiplex_2.dbc")
    msg = db.get_message_by_name("Extended")
    names = ["S0", "S3", "S5"]
    decode, fast = values_decoder(msg, names)
    assert not fast
    page0 = msg.encode({"S0": 0, "S1": 0, "S2": 0, "S3": 7, "S6": 1, "S7": 0}, strict=False)
    assert decode(page0) == [0, 7, None]


def test_a_container_message_falls_back() -> None:
    inner = Message(0x10, "Inner", 2, [Signal("I_Value", 0, 16)], header_id=0x10)
    container = Message(0x200, "Box", 8, [], contained_messages=[inner])
    assert container.is_container
    assert _fastpath.signal_unpacker(container, ["I_Value"]) is None
    decode, fast = values_decoder(container, ["I_Value"])
    assert not fast
    with pytest.raises(cantools.database.DecodeError):  # cantools' own refusal
        decode(bytes(8))


def test_a_message_cantools_cannot_decode_keeps_its_refusal() -> None:
    """vw_mqb.dbc's PLA_01 has overlapping signals: cantools refuses every payload, and
    so does the decoder (the pipeline counts such frames as undecodable)."""
    db = load_dbc(ROOT / "tests" / "fixtures" / "dbc" / "vw_mqb.dbc", strict=False)
    msg = db.get_message_by_name("PLA_01")
    decode, fast = values_decoder(msg, [s.name for s in msg.signals])
    assert not fast
    with pytest.raises(cantools.database.DecodeError):
        decode(bytes(8))


def test_a_probe_that_differs_keeps_cantools(monkeypatch: pytest.MonkeyPatch) -> None:
    """If cantools ever decoded differently (an upgrade), the shortcut is not taken."""
    db = cantools.database.load_string(_FLOAT_DBC, database_format="dbc")
    msg = db.get_message_by_name("PLAIN")
    real = msg.decode

    def decode_rounding(data: bytes, **kw: Any) -> Any:
        d = real(data, **kw)
        d["P_Value"] = round(d["P_Value"])  # a cantools that rounded its scaled values
        return d

    monkeypatch.setattr(msg, "decode", decode_rounding)
    decode, fast = values_decoder(msg, ["P_Value", "P_Valid"])
    assert not fast
    assert decode((1234).to_bytes(2, "little") + bytes(6)) == [123, 0]


def test_nothing_to_decode_is_not_fast() -> None:
    db = cantools.database.load_string(_FLOAT_DBC, database_format="dbc")
    assert _fastpath.signal_unpacker(db.get_message_by_name("PLAIN"), []) is None


# ------------------------------------------------------------------ the pipeline on it


def test_the_pipeline_reports_which_inputs_take_the_fast_path() -> None:
    cfg = load_config(BENCH16_YAML)
    paths = Pipeline(cfg, load_config_dbc(cfg)).decode_paths
    assert paths and set(paths.values()) == {"fast"}
    cfg = load_config(ROOT / "tests" / "fixtures" / "dbc" / "multiplex_2.yaml")
    paths = Pipeline(cfg, load_config_dbc(cfg)).decode_paths
    assert paths["Extended"] == "cantools"  # multiplexed
    assert paths["QV_Reset"] == "fast"


def _cantools_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_fastpath, "signal_unpacker", lambda message, names: None)


@pytest.mark.parametrize("path", FIXTURE_CONFIGS, ids=lambda p: p.name)
def test_the_pipeline_on_the_fast_path_equals_it_on_cantools(
    path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Random payloads (and wrong lengths) of every input id into a pipeline on the fast
    path and one on cantools' decode alone: the same sample table, the same counts."""
    cfg = load_config(path)
    db = load_config_dbc(cfg)
    fast = Pipeline(cfg, db)
    ids = sorted(fast._routes)

    def on_cantools() -> Pipeline:
        with monkeypatch.context() as m:
            _cantools_only(m)
            p = Pipeline(cfg, db)
        assert set(p.decode_paths.values()) == {"cantools"}
        return p

    @settings(FUZZ, max_examples=max(10, EXAMPLES // 5))  # two pipelines built per example
    @given(
        frames=st.lists(
            st.tuples(
                st.sampled_from(ids),
                st.integers(0, 64),
                st.booleans(),
                st.randoms(use_true_random=False),
            ),
            min_size=1,
            max_size=200,
        )
    )
    def check(frames: list[Any]) -> None:
        a, b = Pipeline(cfg, db), on_cantools()
        t = 0.0
        for key, length, right, rng in frames:
            route = a._routes[key]
            n = route.length if right else length
            data = bytes(rng.getrandbits(8) for _ in range(n))
            ext = bool(key & 0x80000000)
            msg = can.Message(
                arbitration_id=key & 0x1FFFFFFF, is_extended_id=ext, data=data, is_fd=n > 8
            )
            for p in (a, b):
                p.feed(msg, t)
            t += 0.001
        assert a.stats == b.stats
        for name in ("values", "validity", "t_last", "t_valid", "fresh"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a.reset_gate.refused == b.reset_gate.refused
        assert a._reset_decisions == b._reset_decisions
        ra, rb = a.step(t), b.step(t)
        assert [bytes(f.data) for f in ra.frames] == [bytes(f.data) for f in rb.frames]

    check()


def test_a_replay_names_the_inputs_not_on_the_fast_path(tmp_path: Path, capsys: Any) -> None:
    from gateway.cli import main
    from gateway.files.logs.write import LogWriter

    config = ROOT / "tests" / "fixtures" / "dbc" / "multiplex_2.yaml"
    db = load_config_dbc(load_config(config))
    msg = db.get_message_by_name("Extended")
    pages = [
        {"S0": 0, "S1": 0, "S2": 0, "S3": 7, "S6": 1, "S7": 3},
        {"S0": 1, "S5": 9, "S6": 2, "S8": 0},
    ]
    log = tmp_path / "mux.asc"
    with LogWriter(log, "asc") as w:
        for k in range(40):
            data = msg.encode(pages[k % 2], strict=False)
            frame = can.Message(arbitration_id=msg.frame_id, is_extended_id=True, data=data)
            w.write(frame, 0.01 * k)
    assert main(["replay", str(log), "-c", str(config), "-o", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "out" / "mux.summary.json").read_text())
    assert summary["decode"]["Extended"] == "cantools"
    assert "through cantools' decode (not on the fast path): Extended" in out
    assert summary["pipeline"]["accepted"] == 40
