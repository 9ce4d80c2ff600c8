"""The Pipeline over python-can's virtual bus (one process, no mocks)."""

from __future__ import annotations

import itertools

import can
import numpy as np
import pytest
from kit import BENCH_YAML, valid_at

from gateway.canbus.codec import InputEncoder
from gateway.canbus.dbc import load_config_dbc
from gateway.core.pipeline import FaultEvent, Pipeline
from gateway.core.routes import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED
from gateway.files.config import load_config
from gateway.voter import VoterBank

_channels = itertools.count()
GOOD = [3.4, 3.2, 3.0, 2.9]  # the paper's section 4 initial values


@pytest.fixture()
def rig():
    """Sensors, the gateway and a listener on one virtual channel."""
    cfg = load_config(BENCH_YAML)
    db = load_config_dbc(cfg)
    channel = f"qv-test-{next(_channels)}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
    sensors, gateway, listener = buses
    pipeline = Pipeline(cfg, db)
    # no filters here: python-can's software filtering (virtual) would also drop error
    # frames, which socketcan delivers by its error mask whatever the id filters are
    yield cfg, db, sensors, gateway, listener, pipeline
    for b in buses:
        b.shutdown()


def drain(bus: can.BusABC, pipeline: Pipeline, t: float) -> int:
    n = 0
    while (msg := bus.recv(0)) is not None:
        pipeline.feed(msg, t)
        n += 1
    return n


def cycle(rig, t: float, values=None, validities=None, variables=(0, 1, 2)):
    """Sensors send, the gateway drains, steps and sends; returns (result, decoded outputs)."""
    cfg, db, sensors, gateway, listener, p = rig
    enc = rig_encoder(rig)
    for v in variables:
        vals = values if (values is not None and v == 0) else _nominal(cfg, v)
        ok = validities if (validities is not None and v == 0) else [True] * 4
        for f in enc.encode(v, vals, ok):
            sensors.send(f)
    drain(gateway, p, t)
    res = p.step(t)
    for f in res.frames:
        gateway.send(f)
    decoded = {}
    while (m := listener.recv(0)) is not None:
        if m.arbitration_id >= 0x300:
            decoded[m.arbitration_id] = db.decode_message(
                m.arbitration_id, m.data, decode_choices=False
            )
    return res, decoded


_encoders: dict[int, InputEncoder] = {}


def rig_encoder(rig) -> InputEncoder:
    cfg, db, *_ = rig
    key = id(rig[5])
    if key not in _encoders:
        _encoders[key] = InputEncoder(cfg, db)
    return _encoders[key]


def _nominal(cfg, v: int) -> list[float]:
    return [GOOD, [1.0, 1.1, 1.2, 1.3], [150.0, 151.0, 150.5, 150.2]][v]


def test_outputs_over_the_bus_match_a_bank_on_the_same_samples(rig) -> None:
    cfg, _db, *_, p = rig
    ref = VoterBank([v.params for v in cfg.variables])
    rng = np.random.default_rng(1)
    for k in range(200):
        vals = [round(x + rng.normal(0, 0.3), 2) for x in GOOD]
        if 80 <= k < 120:
            vals[1] = 8.0  # a miscompare on lane 2
        res, decoded = cycle(rig, k * 0.01, values=vals)
        x = np.array([vals, _nominal(cfg, 1), _nominal(cfg, 2)])
        want = ref.step(x, np.ones((3, 4), bool), np.zeros(3, bool))
        np.testing.assert_array_equal(res.output.valid, want.valid)
        assert res.output.voted.tolist() == pytest.approx(want.voted.tolist(), abs=1e-9)
        d = decoded[0x300]
        assert d["AOA_Voted"] == pytest.approx(want.voted[0], abs=0.005 + 1e-9)
        assert d["AOA_Quality"] == want.quality[0]
        assert [d[f"AOA_Valid{i}"] for i in (1, 2, 3, 4)] == want.valid[0].astype(int).tolist()
    assert p.stats.accepted == 200 * 12 and p.stats.unknown_id == 0


def test_kernel_style_filters_cover_every_input(rig) -> None:
    _cfg, _db, sensors, gateway, _listener, p = rig
    ids = {f["can_id"] for f in p.can_filters()}
    assert ids == {0x0A0} | {0x100 + 0x10 * v + n for v in range(3) for n in (1, 2, 3, 4)}
    assert all(f["can_mask"] == 0x7FF and not f["extended"] for f in p.can_filters())
    gateway.set_filters(p.can_filters())
    cycle(rig, 0.0)
    sensors.send(can.Message(arbitration_id=0x300, data=bytes(8), is_extended_id=False))
    sensors.send(can.Message(arbitration_id=0x101, data=bytes(4), is_extended_id=True))
    drain(gateway, p, 0.001)
    assert p.stats.unknown_id == 0 and p.stats.accepted == 12


def test_bad_frames_are_counted_and_survived(rig) -> None:
    _cfg, _db, sensors, gateway, _listener, p = rig
    cycle(rig, 0.0)
    assert p.values[0].tolist() == GOOD
    bad = [
        can.Message(arbitration_id=0x101, data=b"\x01\x02", is_extended_id=False),  # short
        can.Message(arbitration_id=0x102, data=bytes(8), is_extended_id=False),  # long
        can.Message(arbitration_id=0x103, is_remote_frame=True, dlc=4, is_extended_id=False),
        can.Message(arbitration_id=0x101, data=bytes(4), is_extended_id=True),  # ext id 0x101
        can.Message(arbitration_id=0x7AB, data=bytes(4), is_extended_id=False),  # unknown
        can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)),
    ]
    for f in bad:
        sensors.send(f)
    drain(gateway, p, 0.005)
    st = p.stats
    assert (st.bad_length, st.remote, st.error_frames) == (2, 1, 1)
    assert st.unknown_id == 2 and st.rejected == 3
    assert p.values[0].tolist() == GOOD  # the bad frames left the samples alone
    # only bad frames for lane 1..3 from now on: they age into the timeout (0.03 s)
    for k in range(1, 8):
        t = k * 0.01
        for f in bad[:3]:
            sensors.send(f)
        drain(gateway, p, t)
        valid = valid_at(p, t)
        assert valid[0].tolist() == ([True] * 4 if t <= 0.03 + 1e-9 else [False] * 4)
        p.step(t)
    assert p.stats.timeouts > 0


def test_sensor_timeout_gives_validity_0(rig) -> None:
    cfg, db, sensors, gateway, listener, p = rig
    enc = rig_encoder(rig)
    for k in range(60):
        t = k * 0.01
        for v in (0, 1, 2):
            frames = enc.encode(v, _nominal(cfg, v), [True] * 4)
            if v == 0 and k >= 10:
                frames = frames[1:]  # AOA lane 1 falls silent after 0.09 s
            for f in frames:
                sensors.send(f)
        drain(gateway, p, t)
        valid = valid_at(p, t)
        silent_for = t - 0.09
        assert valid[0, 0] == (silent_for <= 0.03 + 1e-9)
        assert valid[0, 1:].all()
        res = p.step(t)
        for f in res.frames:
            gateway.send(f)
    d = None
    while (m := listener.recv(0)) is not None:
        if m.arbitration_id == 0x300:
            d = db.decode_message(0x300, m.data, decode_choices=False)
    assert d is not None
    assert d["AOA_Valid1"] == 0 and d["AOA_Flagged1"] == 1 and d["AOA_Quality"] == 3
    assert d["AOA_Voted"] == pytest.approx(3.0)  # median of 3.2, 3.0, 2.9


def test_never_heard_sensor_is_invalid(rig) -> None:
    p = rig[5]
    assert not valid_at(p, 0.0).any() and np.isnan(p.values).all()
    res = p.step(0.0)
    assert res.output.quality.tolist() == [0, 0, 0]


def test_ready_semantics(rig) -> None:
    cfg, _db, _sensors, _gateway, _listener, p = rig
    enc = rig_encoder(rig)
    assert not p.ready(0.0)  # nothing fresh
    frames = [f for v in (0, 1, 2) for f in enc.encode(v, _nominal(cfg, v))]
    for f in frames[:-1]:
        p.feed(f, 0.0)
        assert p.ready(0.0)  # every lane heard so far is fresh; the others never sent
    p.feed(frames[-1], 0.0)
    assert p.ready(0.0)
    p.step(0.0)
    assert not p.ready(0.005)  # nothing newer than the step
    for f in frames[:-1]:
        p.feed(f, 0.01)
    assert not p.ready(0.01)  # AIRSPEED lane 4 is not timed out yet: wait for it
    assert p.ready(0.031)  # ... until it times out (older than 0.03 s): no longer expected
    p.feed(frames[-1], 0.032)
    assert p.ready(0.032)


def test_ready_ignores_lanes_that_never_sent(rig) -> None:
    _cfg, _db, *_, p = rig
    enc = rig_encoder(rig)
    for f in enc.encode(0, GOOD):
        p.feed(f, 0.0)
    assert p.ready(0.0)  # PITCH_RATE and AIRSPEED never sent: nothing to wait for


def test_events_and_reset(rig) -> None:
    _cfg, db, sensors, _gateway, _listener, p = rig
    events: list[FaultEvent] = []
    for k in range(200):
        vals = list(GOOD)
        if k >= 20:
            vals[1] = 8.0
        res, _ = cycle(rig, k * 0.01, values=vals)
        events += res.events
    kinds = [(e.variable, e.signal, e.kind, e.state) for e in events]
    assert ("AOA", 2, "miscompare", "declared") in kinds
    assert ("AOA", 2, "valid", "lost") in kinds
    assert all(e.variable == "AOA" for e in events)
    lost = next(e for e in events if e.kind == "valid")
    assert lost.t == pytest.approx(next(e.t for e in events if e.kind == "miscompare"))

    # Reset of AOA only (QV_Reset_AOA): one cycle, faults cleared, validity restored.
    # A Reset acts on a rising edge: the source is seen at 0 first
    reset = db.get_message_by_name("QV_Reset")
    sensors.send(can.Message(arbitration_id=0x0A0, data=bytes(1), is_extended_id=False))
    cycle(rig, 1.99, values=GOOD)
    data = reset.encode(
        {"QV_ResetAll": 0, "QV_Reset_AOA": 1, "QV_Reset_PITCH_RATE": 0, "QV_Reset_AIRSPEED": 0}
    )
    sensors.send(can.Message(arbitration_id=0x0A0, data=data, is_extended_id=False))
    res, decoded = cycle(rig, 2.0, values=GOOD)
    assert res.reset.tolist() == [True, False, False]
    got = [(e.variable, e.signal, e.kind, e.state) for e in res.events]
    assert ("AOA", None, "reset", "applied") in got
    (applied,) = [e for e in res.events if e.kind == "reset"]
    assert applied.detail == "QV_Reset.QV_Reset_AOA"
    assert ("AOA", 2, "miscompare", "cleared") in got
    assert ("AOA", 2, "valid", "restored") in got
    assert decoded[0x300]["AOA_Reset"] == 1 and decoded[0x301]["PITCH_RATE_Reset"] == 0
    assert decoded[0x300]["AOA_Valid2"] == 1
    res, decoded = cycle(rig, 2.01, values=GOOD)
    assert not res.reset.any() and decoded[0x300]["AOA_Reset"] == 0
    assert p.stats.resets == 1


def test_reset_all_resets_every_variable(rig) -> None:
    _, db, sensors, *_ = rig
    msg = db.get_message_by_name("QV_Reset")
    data = msg.encode(
        {"QV_ResetAll": 1, "QV_Reset_AOA": 0, "QV_Reset_PITCH_RATE": 0, "QV_Reset_AIRSPEED": 0}
    )
    sensors.send(can.Message(arbitration_id=0x0A0, data=bytes(1), is_extended_id=False))
    sensors.send(can.Message(arbitration_id=0x0A0, data=data, is_extended_id=False))
    res, _ = cycle(rig, 0.0)
    assert res.reset.tolist() == [True, True, True]
    assert sum(e.kind == "reset" for e in res.events) == 3


def test_bus_off_is_reported_in_the_status_frame(rig) -> None:
    _cfg, db, sensors, gateway, _listener, p = rig
    sensors.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
    drain(gateway, p, 0.0)
    assert p.bus_off and p.stats.bus_off == 1
    d = db.decode_message(0x3F0, p.status_frame({"overruns": 2}).data, decode_choices=False)
    assert d["QV_BusOff"] == 1 and d["QV_BusErrors"] == 1 and d["QV_Overruns"] == 2
    sensors.send(can.Message(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True, data=bytes(8)))
    drain(gateway, p, 0.001)
    assert not p.bus_off
    d = db.decode_message(0x3F0, p.status_frame().data, decode_choices=False)
    assert d["QV_BusOff"] == 0 and d["QV_BusErrors"] == 2


def test_a_bus_off_is_held_until_a_status_frame_carried_it(rig) -> None:
    # bus-off, then at once a good frame (the controller is back): the status frame
    # after them still says bus-off, once; the one after that no more
    _cfg, db, sensors, gateway, _listener, p = rig
    sensors.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
    drain(gateway, p, 0.0)
    cycle(rig, 0.001)
    assert not p.bus_off
    frames = [p.status_frame(), p.status_frame()]
    seen = [db.decode_message(0x3F0, f.data, decode_choices=False)["QV_BusOff"] for f in frames]
    assert seen == [1, 0]


def test_status_min_quality_and_frames_rejected(rig) -> None:
    _cfg, db, _sensors, _gateway, _listener, p = rig
    cycle(rig, 0.0, variables=(0, 1))  # AIRSPEED silent: quality 0
    p.feed(can.Message(arbitration_id=0x101, data=b"\x00", is_extended_id=False), 0.001)
    d = db.decode_message(0x3F0, p.status_frame().data, decode_choices=False)
    assert d["QV_MinQuality"] == 0 and d["QV_FramesRejected"] == 1 and d["QV_Cycle"] == 1


def test_take_over_keeps_samples(rig) -> None:
    cfg, db, *_, p = rig
    cycle(rig, 0.0)
    q = Pipeline(cfg, db, bank=p.bank)
    q.take_over(p)
    assert q.values.tolist() == p.values.tolist()
    assert q.ready(0.001) is False
    with pytest.raises(Exception, match="3 variables"):
        Pipeline(cfg, db, bank=VoterBank(cfg.variables[0].params))
