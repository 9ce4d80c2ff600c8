"""The Reset policy: the config's refusals and keys, and the gate's decisions.

(gateway/core/reset.py)
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from kit import bench_dict, write_config

from gateway.canbus.check import check
from gateway.canbus.dbc import load_config_dbc
from gateway.cli import main
from gateway.core.reset import Condition, ResetGate, ResetPolicy
from gateway.errors import ConfigError
from gateway.files.config import load_config

# ------------------------------------------------------------------------------ config


@pytest.mark.parametrize(
    ("where", "signal"),
    [("top", "AOA_1_Valid"), ("top", "AOA_1_Counter"), ("variable", "AOA_2_Value")],
)
def test_a_reset_in_a_sensor_message_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str, signal: str
) -> None:
    """Probe: `reset: [{message: AOA_1_Data, signal: AOA_1_Valid}]` passed check-config
    --strict, and the voter was reset on every frame."""
    data = bench_dict()
    message = signal.rsplit("_", 1)[0] + "_Data"
    ref = [{"message": message, "signal": signal}]
    if where == "top":
        data["reset"] = ref
        for var in data["variables"]:
            var.pop("reset", None)
        key = "reset[0]"
    else:
        data["variables"][1]["reset"] = ref
        key = "variables[1].reset[0]"
    path = write_config(tmp_path, data)
    assert main(["check-config", "--strict", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"error: {path}: {key}.message: a Reset cannot come from {message}, which carries "
        f"sensor values and validities (variables[0].sensors[{int(signal[4]) - 1}]); "
        "give the Reset a message of its own\n"
    )


def test_reset_policy_keys(tmp_path: Path) -> None:
    data = bench_dict()
    data["reset_policy"] = {
        "min_interval_s": 2.5,
        "allow_when": [{"message": "QV_Reset", "signal": "QV_Reset_AOA", "values": [0]}],
    }
    cfg = load_config(write_config(tmp_path, data))
    policy = cfg.reset_policy
    assert policy.min_interval_s == 2.5
    (cond,) = policy.allow_when
    assert cond == Condition(
        "QV_Reset", "QV_Reset_AOA", frozenset({0}), 0.03, "reset_policy.allow_when[0]"
    )
    assert check(cfg, load_config_dbc(cfg)).errors == []
    # the defaults
    default = load_config(write_config(tmp_path, bench_dict(), "d.yaml")).reset_policy
    assert default == ResetPolicy(1.0, ())


@pytest.mark.parametrize(
    ("policy", "pattern"),
    [
        ({"min_interval": 1}, r"reset_policy\.min_interval: unknown key"),
        ({"min_interval_s": -1}, r"reset_policy\.min_interval_s: must be at least 0 \(got -1\)"),
        ({"allow_when": {"message": "X"}}, r"reset_policy\.allow_when: must be a list"),
        (
            {"allow_when": [{"message": "QV_Reset", "signal": "QV_ResetAll", "values": []}]},
            r"reset_policy\.allow_when\[0\]\.values: must be a list of whole numbers",
        ),
        (
            {"allow_when": [{"message": "QV_Reset", "signal": "QV_ResetAll", "timeout_s": 0.001}]},
            r"allow_when\[0\]\.timeout_s: must be at least one cycle",
        ),
        (
            {"allow_when": [{"message": "QV_Reset", "signal": "S", "when": 1}]},
            r"allow_when\[0\]\.when: unknown key",
        ),
        ({"locals": True}, r"reset_policy\.locals: unknown key"),
    ],
)
def test_reset_policy_errors_name_the_key(tmp_path: Path, policy: Any, pattern: str) -> None:
    data = bench_dict()
    data["reset_policy"] = policy
    with pytest.raises(ConfigError) as info:
        load_config(write_config(tmp_path, data))
    msg = str(info.value)
    assert "\n" not in msg and re.search(pattern, msg), msg


def test_allow_when_is_checked_against_the_dbc(tmp_path: Path) -> None:
    data = bench_dict()
    data["reset_policy"] = {
        "allow_when": [
            {"message": "QV_Resett", "signal": "X"},
            {"message": "QV_Reset", "signal": "QV_ResetAll", "values": [2]},
        ]
    }
    cfg = load_config(write_config(tmp_path, data))
    found = [str(p) for p in check(cfg, load_config_dbc(cfg)).errors]
    assert found[0] == (
        "reset_policy.allow_when[0].message: message 'QV_Resett' is not in quadvote.dbc "
        "(did you mean 'QV_Reset'?)"
    )
    assert found[1] == (
        "reset_policy.allow_when[1].values: signal QV_ResetAll (0..1) can never be 2"
    )


# ------------------------------------------------------------------------------ the gate

SRC = "QV_Reset.QV_ResetAll"


def decisions(out: list[Any]) -> list[tuple[int, bool, str]]:
    return [(d.variable, d.accepted, d.reason) for d in out]


def test_edges_not_levels() -> None:
    gate = ResetGate(ResetPolicy(min_interval_s=0.0), 2)
    assert gate.level(SRC, 1, [0, 1], 0.00) == []  # first seen at 1: no edge
    assert gate.level(SRC, 1, [0, 1], 0.01) == []
    assert gate.level(SRC, 0, [0, 1], 0.02) == []
    out = gate.level(SRC, 1, [0, 1], 0.03)
    assert decisions(out) == [(0, True, ""), (1, True, "")]
    # held at 1 for a hundred frames: nothing more
    assert all(gate.level(SRC, 1, [0, 1], 0.04 + k * 0.01) == [] for k in range(100))
    assert gate.accepted == 2


def test_rate_limit_per_variable() -> None:
    gate = ResetGate(ResetPolicy(min_interval_s=1.0), 2)
    gate.level(SRC, 0, [0, 1], 0.0)
    assert decisions(gate.level(SRC, 1, [0], 0.1)) == [(0, True, "")]
    gate.level(SRC, 0, [0], 0.2)
    out = gate.level(SRC, 1, [0, 1], 0.5)
    assert out[0].variable == 0 and not out[0].accepted
    assert out[0].reason == "rate limit: the previous Reset was 0.4 s ago (min_interval_s 1)"
    assert (out[1].variable, out[1].accepted) == (1, True)  # variable 1 had none
    gate.level(SRC, 0, [0], 0.6)
    assert decisions(gate.level(SRC, 1, [0], 1.2)) == [(0, True, "")]


def test_refusals_of_a_flapping_source_are_coalesced() -> None:
    gate = ResetGate(ResetPolicy(min_interval_s=1.0), 1)
    written = []
    for k in range(200):  # toggling every frame for 2 s at 100 Hz: 100 rising edges
        written += gate.level(SRC, k % 2, [0], k * 0.01)
    assert gate.accepted == 2 and gate.refused == 98  # at 0.01 s and 1.01 s
    refused = [d for d in written if not d.accepted]
    assert len(refused) == 2  # one per second of flapping, the rest counted
    assert refused[1].reason.endswith(
        "(48 more refused for this reason since the last one recorded)"
    )


def test_inhibit_conditions() -> None:
    on_ground = Condition("ADC_Discretes", "OnGround", frozenset({1}), 0.5, "k")
    gate = ResetGate(ResetPolicy(min_interval_s=0.0, allow_when=(on_ground,)), 1)
    gate.level(SRC, 0, [0], 0.0)
    (d,) = gate.level(SRC, 1, [0], 0.1)
    assert not d.accepted and d.reason == (
        "inhibited: ADC_Discretes.OnGround not received yet (allowed: 1)"
    )
    gate.condition(0, 0, 0.2)  # in the air
    gate.level(SRC, 0, [0], 0.25)
    (d,) = gate.level(SRC, 1, [0], 0.3)
    assert d.reason == "inhibited: ADC_Discretes.OnGround is 0 (allowed: 1)"
    gate.condition(0, 1, 0.4)  # on ground
    gate.level(SRC, 0, [0], 0.45)
    assert decisions(gate.level(SRC, 1, [0], 0.5)) == [(0, True, "")]
    gate.level(SRC, 0, [0], 1.5)
    (d,) = gate.level(SRC, 1, [0], 1.6)  # the discrete stopped coming
    assert d.reason == "inhibited: ADC_Discretes.OnGround not received for 1.2 s (timeout_s 0.5)"
    # a local request passes the same conditions
    (d,) = gate.decide("local:uid=0(root),pid=1", [0], 1.7)
    assert not d.accepted and d.source == "local:uid=0(root),pid=1"


def test_only_from_e2e_protected_frames_when_e2e_is_configured() -> None:
    gate = ResetGate(ResetPolicy(min_interval_s=0.0), 1, require_e2e=True)
    gate.level(SRC, 0, [0], 0.0)
    (d,) = gate.level(SRC, 1, [0], 0.1)  # an unprotected frame
    assert d.reason == "not from an E2E-protected frame (E2E is configured)"
    gate.level(SRC, 0, [0], 0.2, e2e="ok")
    (d,) = gate.level(SRC, 1, [0], 0.3, e2e="crc")  # protected, but corrupted
    assert d.reason == "the frame failed its E2E check (crc)"
    assert decisions(gate.level(SRC, 1, [0], 0.4, e2e="ok")) == [(0, True, "")]


# ------------------------------------------------------------------------------ in the pipeline

AOA_RANGE_OK = [3.0, 3.1, 30.0, 2.9]  # signal 3 reads 30 deg against 3


def _pipeline(tmp_path: Path, **top: Any) -> tuple[Any, Any, Any]:
    from gateway.canbus.codec import InputEncoder
    from gateway.core.pipeline import Pipeline

    data = bench_dict()
    data.update(top)
    cfg = load_config(write_config(tmp_path, data))
    db = load_config_dbc(cfg)
    return Pipeline(cfg, db), InputEncoder(cfg, db), db


def _run(
    p: Any, enc: Any, db: Any, reset_bits: Any, cycles: int, aoa: list[float] = AOA_RANGE_OK
) -> list[Any]:
    """``cycles`` steps at 100 Hz, all sensors sending, QV_Reset with ``reset_bits(k)``."""
    import can

    msg = db.get_message_by_name("QV_Reset")
    events = []
    for k in range(cycles):
        t = k * 0.01
        for v, vals in enumerate([aoa, [1.0, 1.1, 1.2, 1.3], [150.0, 151.0, 150.5, 150.2]]):
            for f in enc.encode(v, vals, [True] * 4):
                p.feed(f, t)
        bits = {
            "QV_ResetAll": 0,
            "QV_Reset_AOA": 0,
            "QV_Reset_PITCH_RATE": 0,
            "QV_Reset_AIRSPEED": 0,
        }
        bits.update(reset_bits(k))
        p.feed(
            can.Message(arbitration_id=msg.frame_id, data=msg.encode(bits), is_extended_id=False), t
        )
        events += p.step(t).events
    return events


def test_a_stuck_reset_cannot_hide_a_failed_sensor(tmp_path: Path) -> None:
    """Probe: a Reset source set on every frame kept a sensor reading 30 deg against 3 in the
    vote, at quality 4, with 100 "reset applied" rows a second."""
    p, enc, db = _pipeline(tmp_path)
    events = _run(p, enc, db, lambda k: {"QV_ResetAll": int(k >= 5)}, 300)
    resets = [e for e in events if e.kind == "reset"]
    assert [(e.variable, e.state) for e in resets] == [
        ("AOA", "applied"),
        ("PITCH_RATE", "applied"),
        ("AIRSPEED", "applied"),
    ]  # the one rising edge, at cycle 5
    assert resets[0].t == pytest.approx(0.05)
    declared = [(e.signal, e.kind) for e in events if e.state == "declared" and e.variable == "AOA"]
    assert (3, "miscompare") in declared or (3, "range") in declared
    assert p.stats.resets == 1


def test_a_flapping_reset_is_rate_limited_and_its_refusals_coalesced(tmp_path: Path) -> None:
    p, enc, db = _pipeline(tmp_path)
    events = _run(p, enc, db, lambda k: {"QV_Reset_AOA": k % 2}, 300)  # 150 rising edges in 3 s
    resets = [(e.state, e.t) for e in events if e.kind == "reset"]
    applied = [t for state, t in resets if state == "applied"]
    assert applied == pytest.approx([0.01, 1.01, 2.01])
    refused = [e for e in events if e.kind == "reset" and e.state == "refused"]
    assert len(refused) == 3  # one written per interval, the others counted in it
    assert refused[0].detail.startswith("QV_Reset.QV_Reset_AOA: rate limit: the previous Reset")
    assert p.stats.resets_refused == 150 - 3


def test_an_inhibit_condition_from_another_signal(tmp_path: Path) -> None:
    p, enc, db = _pipeline(
        tmp_path,
        reset_policy={
            "min_interval_s": 0,
            "allow_when": [{"message": "QV_Reset", "signal": "QV_Reset_AIRSPEED", "values": [1]}],
        },
    )
    # an edge of ResetAll at cycle 3 with the condition 0, at cycle 8 with it 1
    bits = lambda k: {"QV_ResetAll": int(k in (3, 8)), "QV_Reset_AIRSPEED": int(k >= 6)}  # noqa: E731
    events = [e for e in _run(p, enc, db, bits, 10) if e.kind == "reset" and e.variable == "AOA"]
    assert [(e.state, e.t) for e in events] == [("refused", 0.03), ("applied", 0.08)]
    assert events[0].detail == (
        "QV_Reset.QV_ResetAll: inhibited: QV_Reset.QV_Reset_AIRSPEED is 0 (allowed: 1)"
    )


def test_reset_rows_in_the_record_carry_source_and_reason(tmp_path: Path) -> None:
    from gateway.files.record import Record, read_events

    p, enc, db = _pipeline(tmp_path)
    events = _run(p, enc, db, lambda k: {"QV_Reset_AOA": int(k in (2, 4))}, 6)
    with Record(tmp_path / "r.sqlite", instance="bench") as rec:
        rec.append(events)
    rows = [(r.state, r.detail) for r in read_events(tmp_path / "r.sqlite") if r.kind == "reset"]
    assert rows == [
        ("applied", "QV_Reset.QV_Reset_AOA"),
        (
            "refused",
            "QV_Reset.QV_Reset_AOA: rate limit: the previous Reset was 0.02 s ago "
            "(min_interval_s 1)",
        ),
    ]
