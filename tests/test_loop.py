"""The real-time loop over python-can's virtual bus, in one process (no mocks).

Timing is asserted only with generous bounds: this runs on shared, noisy
machines; the figures are measured by bench/gateway.py.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest
from gatewaykit import (
    Sensors,
    decode_outputs,
    demo_config,
    drain,
    make_rig,
    rig_from_file,
    unique_channel,
    wait_for,
    write_config,
)

from gateway.codec import InputEncoder, decode
from gateway.errors import BusError
from gateway.loop import LoopSettings, carry_state, run_in_thread
from gateway.scenario import paper_section4
from gateway.sdnotify import SdNotify
from gateway.voter import VoterBank

STEADY = ([3.4, 3.2, 3.0, 2.9], [True, True, True, True])


@pytest.fixture
def restore_signals() -> Iterator[None]:
    saved = {s: signal.getsignal(s) for s in (signal.SIGHUP, signal.SIGTERM, signal.SIGINT)}
    yield
    for s, handler in saved.items():
        signal.signal(s, handler)


def test_settings_validate() -> None:
    assert LoopSettings(100.0).period_s == pytest.approx(0.01)
    assert LoopSettings(100.0).late_s == pytest.approx(0.001)
    with pytest.raises(ValueError, match="mode must be one of timer, frame"):
        LoopSettings(100.0, mode="fast")
    with pytest.raises(ValueError, match="rate_hz"):
        LoopSettings(0.0)


@pytest.mark.parametrize("mode", ["timer", "frame"])
def test_loop_cycles_and_every_output_frame_decodes(mode: str) -> None:
    rig = make_rig(mode)
    monitor = rig.monitor()
    sensors = Sensors(rig, lambda k: STEADY)
    sensors.start()
    stats = rig.loop.run(1.0)
    sensors.stop()
    assert 90 <= stats.slots <= 101 and stats.steps == stats.slots
    assert stats.slots + stats.missed_deadlines in range(99, 102)
    frames = rig.outputs(drain(monitor, []))
    monitor.shutdown()
    rig.bus.shutdown()
    by_id = {rig.db.get_message_by_frame_id(f.arbitration_id).name for f in frames}
    assert by_id == {"AOA_Vote", "QV_Status"}
    for f in frames:  # every frame on the bus decodes with the DBC, exactly its length
        msg = rig.db.get_message_by_frame_id(f.arbitration_id)
        assert len(f.data) == msg.length
        decode(msg, bytes(f.data))
    outputs = decode_outputs(rig, frames)
    assert len(outputs) == stats.frames_out == stats.steps
    last = outputs[-1]
    assert last["AOA_Quality"] == 4 and last["AOA_Voted"] == pytest.approx(3.1, abs=0.006)
    status = [
        decode(rig.db.get_message_by_name("QV_Status"), bytes(f.data))
        for f in frames
        if f.arbitration_id == rig.db.get_message_by_name("QV_Status").frame_id
    ]
    assert len(status) == stats.status_frames == stats.steps
    assert status[-1]["QV_Cycle"] == stats.steps % 65536
    assert status[-1]["QV_Mode"] == (1 if mode == "frame" else 0)
    if mode == "frame":
        assert stats.frame_steps >= 0.8 * stats.steps  # on the sensors' frames, not the timer
        assert stats.frame_steps + stats.fallback_steps == stats.steps
    # lateness is measured for every slot; generous bounds only
    assert len(stats.lateness_s) == stats.slots
    assert min(stats.lateness_s) >= 0.0 and np.median(stats.lateness_s) < 0.005
    assert len(stats.cpu_s) == stats.slots and len(stats.latency_s) > 0.8 * stats.steps


def test_deadlines_are_absolute_and_overruns_are_counted() -> None:
    """A slow cycle is an overrun: the missed deadlines are skipped and counted."""
    rig = make_rig("timer")
    stalls = {20: 0.035, 40: 0.012}  # slot -> extra work (s)

    def slow(loop: object) -> None:
        extra = stalls.get(rig.loop.stats.slots)
        if extra:
            time.sleep(extra)

    rig.loop.after_slot = slow
    t0 = time.monotonic()
    stats = rig.loop.run(1.0)
    elapsed = time.monotonic() - t0
    rig.bus.shutdown()
    assert stats.overruns >= 2 and stats.missed_deadlines >= 4  # 3 + 1 at least
    overruns = [i for i in stats.incidents if i.kind == "overrun"]
    assert len(overruns) == stats.overruns
    assert max(i.excess_s for i in overruns) >= 0.035 - 0.01 - 0.005  # slot 20's stall
    assert stats.slots + stats.missed_deadlines in range(99, 102)  # no drift, no burst
    assert elapsed == pytest.approx(1.0, abs=0.2)


def test_gc_frozen_while_running_and_status_every_n_cycles() -> None:
    """freeze_gc (on in every config by default) holds while the loop runs, and only then;
    ``status_every`` spaces the status frames."""
    import dataclasses
    import gc

    config = dataclasses.replace(demo_config(), status_every=5)
    rig = make_rig("timer", config)
    assert rig.loop.settings.freeze_gc and rig.loop.settings.status_divisor == 5
    frozen: list[int] = []
    rig.loop.after_slot = lambda loop: frozen.append(gc.get_freeze_count())
    assert gc.get_freeze_count() == 0
    stats = rig.loop.run(0.3)
    rig.bus.shutdown()
    assert frozen and min(frozen) > 1000  # cantools, numpy, the pipeline: permanent
    assert gc.get_freeze_count() == 0
    assert stats.status_frames == stats.steps // 5 > 0


def reference_outputs(rig, scenario) -> list[dict]:  # type: ignore[no-untyped-def]
    """A VoterBank stepped on the scenario's samples as the DBC carries them."""
    encoder = InputEncoder(rig.config, rig.db)
    routes = {}
    for lane, sensor in enumerate(rig.config.variables[0].sensors):
        msg = rig.db.get_message_by_name(sensor.message)
        routes[msg.frame_id] = (lane, msg, sensor)
    bank = VoterBank([rig.config.variables[0].params])
    out = []
    for k in range(len(scenario)):
        values = np.zeros(4)
        valid = np.zeros(4, dtype=bool)
        for frame in encoder.encode(0, scenario.values[k], scenario.validities[k]):
            lane, msg, sensor = routes[frame.arbitration_id]
            d = decode(msg, bytes(frame.data))
            values[lane] = d[sensor.value]
            valid[lane] = int(d[sensor.validity]) in sensor.valid_values
        o = bank.step(values[None, :], valid[None, :], np.array([bool(scenario.reset[k])]))
        out.append(
            {
                "voted": float(o.voted[0]),
                "faded": float(o.faded[0]),
                "quality": int(o.quality[0]),
                **{f"valid{i + 1}": int(o.valid[0, i]) for i in range(4)},
                **{f"miscompare{i + 1}": int(o.miscompare[0, i]) for i in range(4)},
                **{f"range{i + 1}": int(o.range[0, i]) for i in range(4)},
                **{f"flagged{i + 1}": int(o.flagged[0, i]) for i in range(4)},
                **{f"osc{i + 1}": int(o.osc[0, i]) for i in range(4)},
                "split_confirmed": int(o.split_confirmed[0]),
            }
        )
    return out


def test_frame_mode_outputs_carry_exactly_what_the_voter_computes() -> None:
    """Paper section 4 through the bus in frame-triggered mode, compared with a VoterBank.

    The sensors run in lockstep with the gateway (the next cycle's frames go out
    when the previous output frame is seen), so that every step votes exactly one
    scenario row whatever the machine's load. A row that arrives after its
    slot's step is voted at the next slot's deadline (the timer fallback, with
    the same fresh samples), the next one on ready(): both paths are compared.
    """
    scenario = paper_section4(100.0)
    rig = make_rig("frame")
    expected = reference_outputs(rig, scenario)
    out_id = rig.db.get_message_by_name("AOA_Vote").frame_id
    listen = rig.vbus(can_filters=[{"can_id": out_id, "can_mask": 0x7FF}])
    send = rig.vbus()
    encoder = InputEncoder(rig.config, rig.db)
    got: list[can.Message] = []
    thread = run_in_thread(rig.loop)
    try:
        for k in range(len(scenario)):
            for frame in encoder.encode(0, scenario.values[k], scenario.validities[k]):
                send.send(frame)
            msg = listen.recv(2.0)
            assert msg is not None, f"no output for scenario row {k}"
            got.append(msg)
    finally:
        rig.loop.request_stop()
        thread.join(5.0)
        listen.shutdown()
        send.shutdown()
        rig.bus.shutdown()
    stats = rig.loop.stats
    assert stats.frame_steps >= 0.3 * stats.steps  # ready() triggered a good part of them
    decoded = decode_outputs(rig, got)
    assert len(decoded) == len(expected)
    resolution = 0.01
    for k, (d, e) in enumerate(zip(decoded, expected, strict=True)):
        where = f"cycle {k} (t={scenario.t[k]:.2f} s)"
        assert abs(d["AOA_Voted"] - e["voted"]) <= resolution / 2 + 1e-9, where
        assert abs(d["AOA_Faded"] - e["faded"]) <= resolution / 2 + 1e-9, where
        assert d["AOA_Quality"] == e["quality"], where
        for i in range(1, 5):
            for name, key in (
                ("Valid", "valid"),
                ("Miscompare", "miscompare"),
                ("Range", "range"),
                ("Flagged", "flagged"),
                ("Osc", "osc"),
            ):
                assert d[f"AOA_{name}{i}"] == e[f"{key}{i}"], f"{where}: {name}{i}"
        assert d["AOA_SplitConfirmed"] == e["split_confirmed"], where
    # the paper's timeline is in there: signal 2 lost at ~7.6 s, back at ~21.5 s
    lost = next(k for k, d in enumerate(decoded) if d["AOA_Valid2"] == 0)
    assert scenario.t[lost] == pytest.approx(7.6, abs=0.15)
    assert len(stats.latency_s) == len(scenario)  # one per row voted


def test_sensor_timeout_gives_validity_0() -> None:
    rig = make_rig("timer")
    silent = {"lane": None}

    def values(k: int):  # type: ignore[no-untyped-def]
        v, ok = list(STEADY[0]), list(STEADY[1])
        return v, ok

    monitor = rig.monitor()
    sensors = Sensors(rig, values)
    thread = run_in_thread(rig.loop)
    sensors.start()
    try:
        assert wait_for(lambda: rig.loop.stats.steps > 30)
        sensors.stop()  # every sensor falls silent
        silent["lane"] = "all"
        assert wait_for(lambda: rig.pipeline.stats.timeouts >= 4 * 5, timeout=5.0)
        frames: list[can.Message] = []
        assert wait_for(
            lambda: any(o["AOA_Quality"] == 0 for o in decode_outputs(rig, drain(monitor, frames))),
            timeout=5.0,
        )
    finally:
        rig.loop.request_stop()
        thread.join(5.0)
        monitor.shutdown()
        rig.bus.shutdown()
    outputs = decode_outputs(rig, frames)
    last = outputs[-1]
    assert [last[f"AOA_Valid{i}"] for i in range(1, 5)] == [0, 0, 0, 0]
    assert last["AOA_Quality"] == 0
    assert all(last[f"AOA_Flagged{i}"] == 1 for i in range(1, 5))


def test_one_sensor_timing_out_loses_only_its_validity() -> None:
    rig = make_rig("frame", demo_config(0.1))
    encoder = InputEncoder(rig.config, rig.db)
    monitor = rig.monitor()
    tx = rig.vbus()
    thread = run_in_thread(rig.loop)
    try:
        for k in range(80):
            frames = encoder.encode(0, *STEADY)
            for frame in frames if k < 30 else frames[:2] + frames[3:]:  # lane 3 goes silent
                tx.send(frame)
            time.sleep(0.01)
        frames_out = drain(monitor, [], wait=0.1)
    finally:
        rig.loop.request_stop()
        thread.join(5.0)
        monitor.shutdown()
        tx.shutdown()
        rig.bus.shutdown()
    last = decode_outputs(rig, frames_out)[-1]
    assert [last[f"AOA_Valid{i}"] for i in range(1, 5)] == [1, 1, 0, 1]
    assert last["AOA_Quality"] == 3
    # frame mode does not wait for a timed-out sensor: steps stay frame-triggered
    assert rig.loop.stats.frame_steps > 50


def test_malformed_and_error_frames_are_counted_and_survived() -> None:
    rig = make_rig("timer")
    monitor = rig.monitor()
    sensors = Sensors(rig, lambda k: STEADY)
    tx = rig.vbus()
    aoa1 = rig.db.get_message_by_name("AOA_1_Data").frame_id
    thread = run_in_thread(rig.loop)
    sensors.start()
    try:
        assert wait_for(lambda: rig.loop.stats.steps > 20)
        bad = [
            can.Message(arbitration_id=aoa1, data=b"\x01\x02", is_extended_id=False),  # short
            can.Message(arbitration_id=aoa1, data=bytes(8), is_extended_id=False),  # long
            can.Message(arbitration_id=aoa1, is_remote_frame=True, dlc=4, is_extended_id=False),
            can.Message(
                arbitration_id=aoa1, is_error_frame=True, data=bytes(8), is_extended_id=False
            ),
            can.Message(arbitration_id=aoa1, data=bytes(4), is_extended_id=True),  # other id type
            can.Message(arbitration_id=0x7AB, data=bytes(8), is_extended_id=False),  # unknown
        ]
        for _ in range(5):
            for m in bad:
                tx.send(m)
            time.sleep(0.02)
        before = rig.loop.stats.steps
        assert wait_for(lambda: rig.loop.stats.steps > before + 20)
    finally:
        rig.loop.request_stop()
        thread.join(5.0)
        sensors.stop()
        tx.shutdown()
    st = rig.pipeline.stats
    assert st.bad_length == 10 and st.remote == 5 and st.error_frames == 5
    frames = rig.outputs(drain(monitor, []))
    monitor.shutdown()
    rig.bus.shutdown()
    outputs = decode_outputs(rig, frames)
    assert outputs[-1]["AOA_Quality"] == 4  # the good frames kept the variable healthy
    status_msg = rig.db.get_message_by_name("QV_Status")
    status = [
        decode(status_msg, bytes(f.data)) for f in frames if f.arbitration_id == status_msg.frame_id
    ]
    assert status[-1]["QV_FramesRejected"] == 15 and status[-1]["QV_BusErrors"] == 5


def test_interface_lost_keeps_cycling_and_reconnects() -> None:
    channel = unique_channel()
    allow = threading.Event()
    allow.set()
    opened: list[can.BusABC] = []

    def opener() -> can.BusABC:
        if not allow.is_set():
            raise BusError(f"cannot open virtual channel {channel}: No such device")
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        opened.append(bus)
        return bus

    rig = make_rig("timer", opener=opener, channel=channel)
    loop, gw, pipeline = rig.loop, rig.bus, rig.pipeline
    monitor = rig.monitor()
    sensors = Sensors(rig, lambda k: STEADY)
    thread = run_in_thread(loop)
    sensors.start()
    try:
        assert wait_for(lambda: loop.stats.steps > 30)
        allow.clear()
        opened[0].shutdown()  # the interface disappears
        assert wait_for(lambda: not gw.connected, timeout=2.0)
        slots = loop.stats.slots
        time.sleep(0.6)  # the loop keeps cycling without input
        assert loop.stats.slots >= slots + 40
        drain(monitor, [])
        allow.set()
        assert wait_for(lambda: gw.connected, timeout=10.0)
        frames: list[can.Message] = []
        assert wait_for(lambda: len(decode_outputs(rig, drain(monitor, frames))) >= 10)
    finally:
        loop.request_stop()
        thread.join(5.0)
        sensors.stop()
        monitor.shutdown()
        gw.shutdown()
    assert gw.stats.disconnects == 1 and gw.stats.reconnects == 1
    assert gw.stats.reconnect_failures >= 1
    outputs = decode_outputs(rig, frames)
    assert outputs, "no output after the reconnect"
    # the outage starved every sensor: the outputs honestly show it
    assert outputs[0]["AOA_Quality"] == 0
    assert pipeline.stats.timeouts > 0


def test_sighup_reload_keeps_voter_state_and_rejects_a_bad_config(
    tmp_path: Path, restore_signals: None
) -> None:
    from gateway.record import Record

    path = write_config(tmp_path)
    record = Record(tmp_path / "record.sqlite")
    rig = rig_from_file(path, "timer", record=record)
    rig.loop.install_signal_handlers()
    s2 = {"value": 8.0}  # signal 2 far off: a persistent miscompare
    sensors = Sensors(rig, lambda k: ([3.4, s2["value"], 3.0, 2.9], [True] * 4))
    monitor = rig.monitor()
    thread = run_in_thread(rig.loop)
    sensors.start()
    try:
        frames: list[can.Message] = []

        def s2_lost() -> bool:
            drain(monitor, frames)
            outs = decode_outputs(rig, frames)
            return bool(outs) and outs[-1]["AOA_Valid2"] == 0

        assert wait_for(s2_lost, timeout=10.0)
        old_pipeline, old_bank = rig.loop.pipeline, rig.loop.pipeline.bank
        # the new config changes a parameter: signal 2's input timeout
        text = path.read_text().replace("timeout_s: 0.25", "timeout_s: 0.3")
        assert text != path.read_text()
        path.write_text(text)
        os.kill(os.getpid(), signal.SIGHUP)
        assert wait_for(lambda: rig.loop.stats.reloads == 1, timeout=10.0)
        assert rig.loop.pipeline is not old_pipeline and rig.loop.pipeline.bank is not old_bank
        assert rig.loop.pipeline.config.variables[0].sensors[1].timeout_s == 0.3
        frames.clear()
        drain(monitor, frames)
        steps = rig.loop.stats.steps
        assert wait_for(lambda: rig.loop.stats.steps > steps + 30)
        drain(monitor, frames)
        after = decode_outputs(rig, frames)
        # state kept: signal 2 stays failed (a fresh voter would start with it valid)
        assert after and all(o["AOA_Valid2"] == 0 for o in after)
        assert all(o["AOA_Quality"] == 3 for o in after)

        # a bad config is rejected; the running one goes on
        path.write_text(text.replace("rate_hz: 100", "rate_hz: -5"))
        current = rig.loop.pipeline
        os.kill(os.getpid(), signal.SIGHUP)
        assert wait_for(lambda: rig.loop.stats.reload_errors == 1, timeout=10.0)
        assert rig.loop.pipeline is current
        steps = rig.loop.stats.steps
        assert wait_for(lambda: rig.loop.stats.steps > steps + 10)
        assert thread.is_alive()

        os.kill(os.getpid(), signal.SIGTERM)  # stop after the current cycle
        thread.join(5.0)
        assert not thread.is_alive()
    finally:
        rig.loop.request_stop()
        thread.join(5.0)
        sensors.stop()
        monitor.shutdown()
        rig.bus.shutdown()


def test_carry_state_per_variable() -> None:
    from gateway.voter import VoterBank

    params = make_rig().config.variables[0].params
    old = VoterBank([params, params])
    for _ in range(50):  # lane 1 ("B") sees signal 2 far off
        old.step(np.array([[1, 1, 1, 1], [3.0, 9.0, 3.1, 3.05]]), np.ones((2, 4), bool), [0, 0])
    new = VoterBank([params, params])
    kept = carry_state(old, ["A", "B"], new, ["B", "C"])
    assert kept == ["B"]
    state = new.state
    assert state.voted[0] == pytest.approx(old.state.voted[1])
    assert state.voted[1] == 0.0  # "C" starts fresh


def test_watchdog_pings_from_the_loop_and_stops_when_it_stalls(tmp_path: Path) -> None:
    sock_path = str(tmp_path / "notify.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(sock_path)
    notifier = SdNotify(env={"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "100000"})
    stall = threading.Event()
    release = threading.Event()

    def hook(loop: object) -> None:
        if stall.is_set():
            release.wait(10.0)  # the loop hangs here, as a stuck cycle would

    rig = make_rig("timer", loop_kwargs={"notifier": notifier, "after_slot": hook})
    thread = run_in_thread(rig.loop)

    def pings(window: float) -> int:
        listener.settimeout(0.01)
        n = 0
        end = time.monotonic() + window
        while time.monotonic() < end:
            try:
                if listener.recv(4096) == b"WATCHDOG=1":
                    n += 1
            except TimeoutError:
                pass
        return n

    try:
        assert pings(0.5) >= 5  # every 50 ms (half of 100 ms)
        stall.set()
        time.sleep(0.1)
        pings(0.06)  # let a ping already in flight arrive
        assert pings(0.6) == 0  # a stalled loop stops pinging: systemd would restart it
        stall.clear()
        release.set()
        assert pings(0.5) >= 5  # and pings again once it cycles
    finally:
        rig.loop.request_stop()
        release.set()
        thread.join(5.0)
        rig.bus.shutdown()
        listener.close()
    assert rig.loop.stats.overruns >= 1  # the stall is an overrun, counted
    assert math.isfinite(rig.loop.stats.max_lateness_s)
