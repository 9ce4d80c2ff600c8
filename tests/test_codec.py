"""Encoding and decoding through the DBC: round trips, range checks, cantools' strict view."""

from __future__ import annotations

import dataclasses
import math
import random

import cantools
import numpy as np
import pytest
from kit import BENCH16_DBC, BENCH16_YAML, BENCH_DBC, BENCH_YAML, bench_config

from gateway.canbus._fastpath import PackPlan, VectorPacker
from gateway.canbus.codec import (
    InputEncoder,
    OutputEncoder,
    RawSpec,
    decode,
    packer,
)
from gateway.canbus.dbc import load_config_dbc, load_dbc
from gateway.core.pipeline import Pipeline
from gateway.errors import InputError
from gateway.files.config import load_config


@pytest.fixture(scope="module")
def bench():
    cfg = load_config(BENCH_YAML)
    return cfg, load_config_dbc(cfg)


def test_sensor_round_trip(bench) -> None:
    cfg, db = bench
    frames = InputEncoder(cfg, db).encode(
        "AOA", [3.4, -3.2, 45.0, -30.0], [True, False, True, True]
    )
    assert [f.arbitration_id for f in frames] == [0x101, 0x102, 0x103, 0x104]
    assert all(not f.is_extended_id and f.dlc == 4 for f in frames)
    d = decode(db.get_message_by_name("AOA_2_Data"), frames[1].data)
    assert d == {"AOA_2_CRC": 0, "AOA_2_Value": -3.2, "AOA_2_Valid": 0, "AOA_2_Counter": 0}
    p = Pipeline(cfg, db)
    for f in frames:
        p.feed(f, 0.0)
    np.testing.assert_allclose(p.values[0], [3.4, -3.2, 45.0, -30.0])
    assert p.validity[0].tolist() == [True, False, True, True]


def test_input_counter_rolls(bench) -> None:
    cfg, db = bench
    enc = InputEncoder(cfg, db)
    msg = db.get_message_by_name("AOA_1_Data")
    counters = [
        decode(msg, enc.encode(0, [1, 1, 1, 1])[0].data)["AOA_1_Counter"] for _ in range(18)
    ]
    assert counters == [*range(16), 0, 1]


def test_input_encoder_refuses_what_a_sensor_cannot_send(bench) -> None:
    cfg, db = bench
    enc = InputEncoder(cfg, db)
    with pytest.raises(
        InputError,
        match=r"AOA lane 3: 95 does not fit signal AOA_3_Value "
        r"\(-90\.\.90\)",
    ):
        enc.encode("AOA", [0, 0, 95, 0])
    with pytest.raises(InputError, match="AOA lane 1: NaN cannot be sent as a valid sample"):
        enc.encode("AOA", [math.nan, 0, 0, 0])
    frames = enc.encode("AOA", [math.nan, 0, 0, 0], [False, True, True, True])
    assert decode(db.get_message_by_name("AOA_1_Data"), frames[0].data)["AOA_1_Valid"] == 0


def test_raw_spec_limits(bench) -> None:
    _, db = bench
    spec = RawSpec.of(db.get_message_by_name("AOA_Vote").get_signal_by_name("AOA_Voted"))
    # DBC [-30|45] (the voter's range limits) inside the 16 bits
    assert (spec.raw_lo, spec.raw_hi) == (-3000, 4500)
    assert spec.raw(12.345) == (1234, False) or spec.raw(12.345) == (1235, False)
    assert spec.raw(100.0) == (4500, True)
    assert spec.raw(math.nan) == (0, True)
    spd = RawSpec.of(db.get_message_by_name("AIRSPEED_Vote").get_signal_by_name("AIRSPEED_Voted"))
    assert (spd.raw_lo, spd.raw_hi) == (0, 4500)


def _run_random(cfg, db, steps: int, seed: int):
    """The pipeline on random samples (in and out of range, some invalid)."""
    rng = random.Random(seed)
    p = Pipeline(cfg, db)
    enc = InputEncoder(cfg, db)
    results = []
    for k in range(steps):
        t = k * cfg.period_s
        for v, var in enumerate(cfg.variables):
            lo, hi = var.params.range.lower, var.params.range.upper
            span = hi - lo
            vals = [rng.uniform(lo - 0.05 * span, hi + 0.05 * span) for _ in range(4)]
            sig = db.get_message_by_name(var.sensors[0].message).get_signal_by_name(
                var.sensors[0].value
            )
            vals = [min(max(x, sig.minimum), sig.maximum) for x in vals]
            ok = [rng.random() > 0.1 for _ in range(4)]
            for f in enc.encode(v, vals, ok):
                p.feed(f, t)
        results.append(p.step(t))
    return p, results


@pytest.mark.parametrize("path", [BENCH_YAML, BENCH16_YAML])
def test_every_output_frame_decodes_and_carries_the_output(path) -> None:
    cfg = load_config(path)
    db = load_config_dbc(cfg)
    p, results = _run_random(cfg, db, 150, seed=7)
    assert p.stats.out_of_range_encode == 0
    for res in results:
        out = res.output
        assert len(res.frames) == len(cfg.variables)
        for v, (var, frame) in enumerate(zip(cfg.variables, res.frames, strict=True)):
            msg = db.get_message_by_frame_id(frame.arbitration_id)
            assert msg.name == var.output.message and frame.dlc == msg.length
            d = db.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
            # cantools' own strict check agrees that every value is in range
            assert msg.encode(d, strict=True) == bytes(frame.data)
            scale = msg.get_signal_by_name(f"{var.name}_Voted").scale
            assert d[f"{var.name}_Voted"] == pytest.approx(out.voted[v], abs=scale / 2 + 1e-9)
            assert d[f"{var.name}_Faded"] == pytest.approx(out.faded[v], abs=scale / 2 + 1e-9)
            assert d[f"{var.name}_Quality"] == out.quality[v]
            for i in range(4):
                for role, suffix in (
                    ("valid", "Valid"),
                    ("flagged", "Flagged"),
                    ("range", "Range"),
                    ("miscompare", "Miscompare"),
                    ("osc", "Osc"),
                ):
                    assert d[f"{var.name}_{suffix}{i + 1}"] == int(getattr(out, role)[v, i])
            assert d[f"{var.name}_SplitSuspected"] == int(out.split_suspected[v])
            assert d[f"{var.name}_SplitConfirmed"] == int(out.split_confirmed[v])
            assert d[f"{var.name}_Reset"] == 0


def test_output_frames_carry_bytes_and_both_constructors_agree(monkeypatch) -> None:
    """Payloads are immutable bytes (python-can's virtual bus deep-copies them for free);
    the keyword fallback of the vector packer builds the same frames as the fast path."""
    import copy

    from gateway.canbus import _fastpath

    cfg = load_config(BENCH16_YAML)
    db = load_config_dbc(cfg)
    _, results = _run_random(cfg, db, 20, seed=3)
    out, reset = results[-1].output, results[-1].reset
    enc = OutputEncoder(cfg, db)
    assert enc.vector is not None
    fast = enc.encode(out, reset)
    monkeypatch.setattr(_fastpath, "POSITIONAL_FRAMES", False)
    enc.counter -= 1  # the same rolling counter value again
    slow = enc.encode(out, reset)
    keys = ("arbitration_id", "is_extended_id", "is_fd", "bitrate_switch", "dlc", "data")
    for a, b in zip(fast, slow, strict=True):
        assert type(a.data) is bytes and type(b.data) is bytes
        assert [getattr(a, k) for k in keys] == [getattr(b, k) for k in keys]
        assert copy.deepcopy(a.data) is a.data  # the deep copy of the payload is free
    status = Pipeline(cfg, db).status_frame({})
    assert status is not None and type(status.data) is bytes


def test_output_counter_rolls(bench) -> None:
    cfg, db = bench
    p = Pipeline(cfg, db)
    got = []
    for k in range(20):
        frame = p.step(k * 0.01).frames[0]
        got.append(db.decode_message(frame.arbitration_id, frame.data)["AOA_Counter"])
    assert got == [*range(16), 0, 1, 2, 3]


def test_out_of_range_outputs_are_clamped_and_counted(bench) -> None:
    cfg, db = bench
    from gateway.voter import VoterBank

    bank = VoterBank([v.params for v in cfg.variables])
    out = bank.step(np.ones((3, 4)), np.ones((3, 4), bool), np.zeros(3, bool))
    enc = OutputEncoder(cfg, db)
    bad = dataclasses.replace(
        out,
        voted=np.array([200.0, math.nan, -5.0]),  # AOA > 45; NaN; airspeed < 0
        quality=np.array([4, 9, 4]),
    )
    frames = enc.encode(bad, np.zeros(3, bool))
    assert enc.clamped == 4  # 200, NaN, -5, quality 9
    d = [db.decode_message(f.arbitration_id, f.data, decode_choices=False) for f in frames]
    assert d[0]["AOA_Voted"] == 45.0
    assert d[1]["PITCH_RATE_Voted"] == 0.0  # NaN: the previous raw value (0 at start)
    assert d[1]["PITCH_RATE_Quality"] == 4
    assert d[2]["AIRSPEED_Voted"] == 0.0
    for f in frames:  # nothing spilled into a neighbour: strict cantools accepts all
        msg = db.get_message_by_frame_id(f.arbitration_id)
        assert msg.encode(msg.decode(f.data, decode_choices=False), strict=True) == bytes(f.data)


def test_nan_holds_the_previous_value(bench) -> None:
    cfg, db = bench
    from gateway.voter import VoterBank

    bank = VoterBank([v.params for v in cfg.variables])
    out = bank.step(np.ones((3, 4)), np.ones((3, 4), bool), np.zeros(3, bool))
    enc = OutputEncoder(cfg, db)
    enc.encode(dataclasses.replace(out, voted=np.array([12.5, 3.0, 100.0])), np.zeros(3, bool))
    frames = enc.encode(dataclasses.replace(out, voted=np.array([math.nan] * 3)), np.zeros(3, bool))
    d = db.decode_message(frames[0].arbitration_id, frames[0].data)
    assert d["AOA_Voted"] == 12.5


def test_fast_packer_equals_cantools_encode(bench) -> None:
    _, db = bench
    rng = random.Random(3)
    for msg in db.messages:
        pack = packer(msg)
        # the multiplexed bus status frame (a page per bus) is cantools' to encode
        assert pack.__name__ == ("slow" if msg.is_multiplexed() else "fast"), msg.name
        if msg.is_multiplexed():
            continue
        for _ in range(50):
            d = {}
            for sig in msg.signals:
                spec = RawSpec.of(sig)
                d[sig.name] = rng.randint(int(spec.raw_lo), int(spec.raw_hi))
            assert pack(d) == msg.encode(d, scaling=False, strict=True)


def _whole_message_plan(msg) -> PackPlan:
    """A plan filling every signal of ``msg`` from the output matrix (column k: signal k)."""
    names = tuple(s.name for s in msg.signals)
    domain = []
    for sig in msg.signals:
        spec = RawSpec.of(sig)
        domain.append((int(spec.raw_lo), int(spec.raw_hi)))
    return PackPlan(
        message=msg,
        const={},
        names=names,
        pick=None,
        pack=packer(msg),
        counter_mod=1,
        cols=tuple(range(len(names))),
        domain=tuple(domain),
    )


def _random_raws(msg, rng: random.Random) -> dict[str, int]:
    """A raw value inside each signal's range; the ends of it often."""
    d = {}
    for sig in msg.signals:
        spec = RawSpec.of(sig)
        lo, hi = int(spec.raw_lo), int(spec.raw_hi)
        d[sig.name] = rng.choice((lo, hi, rng.randint(lo, hi), rng.randint(lo, hi)))
    return d


@pytest.mark.parametrize("dbc_path", [BENCH_DBC, BENCH16_DBC])
def test_vector_packer_equals_strict_cantools_encode_on_every_message(dbc_path) -> None:
    db = load_dbc(dbc_path)
    rng = random.Random(5)
    for msg in db.messages:
        if msg.is_multiplexed():  # the bus status frame's pages: cantools encodes them
            continue
        plan = _whole_message_plan(msg)
        ncols = len(plan.names)
        vp = VectorPacker.build([plan], ncols)
        assert vp is not None, msg.name
        m = np.zeros((ncols, 1), dtype=np.int64)
        for _ in range(200):
            d = _random_raws(msg, rng)
            m[:, 0] = [d[name] for name in plan.names]
            want = msg.encode(d, scaling=False, strict=True)
            assert bytes(vp.payloads(m)[: msg.length]) == want, (msg.name, d)
            (frame,) = vp.frames(m)
            assert bytes(frame.data) == want and frame.dlc == msg.length
            assert frame.arbitration_id == msg.frame_id
            assert frame.is_extended_id == msg.is_extended_frame


@pytest.mark.parametrize("path", [BENCH_YAML, BENCH16_YAML])
def test_output_encoder_vector_path_equals_strict_cantools_encode(path) -> None:
    """Every output message at once, the constant-filled signals included."""
    cfg = load_config(path)
    db = load_config_dbc(cfg)
    enc = OutputEncoder(cfg, db)
    assert enc.vector is not None
    rng = random.Random(9)
    m = np.zeros_like(enc._matrix)
    for _ in range(200):
        want = []
        for v, p in enumerate(enc.plans):
            d = _random_raws(p.message, rng)
            d.update(p.const)
            m[list(p.cols), v] = [d[name] for name in p.names]
            want.append(p.message.encode(d, scaling=False, strict=True))
        got = enc.vector.frames(m)
        assert [bytes(f.data) for f in got] == want
        assert [f.arbitration_id for f in got] == [p.message.frame_id for p in enc.plans]


_MIXED_DBC = """VERSION ""

BU_: GW

BO_ 512 LITTLE: 8 GW
 SG_ L_A : 0|16@1- (1,0) [-1000|1000] "" GW
 SG_ L_B : 16|3@1+ (1,0) [0|7] "" GW
 SG_ L_C : 19|1@1+ (1,0) [0|1] "" GW

BO_ 513 MIXED: 8 GW
 SG_ M_A : 0|16@1- (1,0) [-1000|1000] "" GW
 SG_ M_B : 23|8@0+ (1,0) [0|255] "" GW
"""


def test_vector_packer_refuses_a_big_endian_signal() -> None:
    db = cantools.database.load_string(_MIXED_DBC, database_format="dbc")
    little = _whole_message_plan(db.get_message_by_name("LITTLE"))
    mixed = _whole_message_plan(db.get_message_by_name("MIXED"))
    assert VectorPacker.build([little], 3) is not None
    assert VectorPacker.build([mixed], 3) is None
    assert VectorPacker.build([little, mixed], 3) is None  # one message is enough


def test_output_encoder_falls_back_on_a_big_endian_output(tmp_path) -> None:
    text = BENCH_DBC.read_text()
    assert " SG_ AOA_Voted : 0|16@1- " in text
    dbc = tmp_path / "motorola.dbc"
    dbc.write_text(text.replace(" SG_ AOA_Voted : 0|16@1- ", " SG_ AOA_Voted : 7|16@0- "))
    cfg = bench_config(tmp_path, dbc=str(dbc))
    db = load_config_dbc(cfg)
    enc = OutputEncoder(cfg, db)
    assert enc.vector is None
    assert OutputEncoder(load_config(BENCH_YAML), load_dbc(BENCH_DBC)).vector is not None
    p, results = _run_random(cfg, db, 30, seed=3)
    assert p._outputs.vector is None
    for res in results:
        frame = res.frames[0]
        msg = db.get_message_by_frame_id(frame.arbitration_id)
        d = msg.decode(bytes(frame.data), decode_choices=False)
        assert msg.encode(d, strict=True) == bytes(frame.data)
        assert d["AOA_Voted"] == pytest.approx(res.output.voted[0], abs=0.005 + 1e-9)


def test_status_frame_saturates_and_wraps(bench) -> None:
    cfg, db = bench
    p = Pipeline(cfg, db)
    frame = p.status_frame(
        {"cycles": 65536 + 5, "overruns": 1000, "late_cycles": 3, "tx_errors": 2}
    )
    assert frame.arbitration_id == 0x3F0
    d = db.decode_message(0x3F0, frame.data, decode_choices=False)
    assert d["QV_Cycle"] == 5 and d["QV_Overruns"] == 255 and d["QV_LateCycles"] == 3
    assert d["QV_TxErrors"] == 2 and d["QV_BusOff"] == 0 and d["QV_Mode"] == 0
