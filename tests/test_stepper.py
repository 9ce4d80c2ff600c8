"""The stepping core on virtual time: what is voted, when, and what a reload keeps.

No bus, no thread, no wall clock (tests/kit/virtual.py): frames are encoded through
the DBC, stamped with virtual times and stepped, so each test gives the same
result on any machine under any load.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from kit import STEADY, VirtualGateway, config_at_rate, demo_config, write_config

from gateway.canbus.codec import InputEncoder, decode
from gateway.core.scenario import paper_section4
from gateway.core.stepper import LoopSettings, carry_state
from gateway.daemon import builder
from gateway.errors import ConfigError
from gateway.voter import VoterBank

PERIOD = 0.01  # the demo config's 100 Hz


def test_settings_validate() -> None:
    assert LoopSettings(100.0).period_s == pytest.approx(0.01)
    assert LoopSettings(100.0).late_s == pytest.approx(0.001)
    with pytest.raises(ValueError, match="mode must be one of timer, frame"):
        LoopSettings(100.0, mode="fast")
    with pytest.raises(ValueError, match="rate_hz"):
        LoopSettings(0.0)


def test_timer_mode_steps_once_per_slot_at_its_deadline() -> None:
    vg = VirtualGateway(mode="timer")
    steps = vg.play([STEADY] * 5)
    assert [s.slot for s in steps] == [0, 1, 2, 3, 4]
    assert [s.t for s in steps] == pytest.approx([0.01, 0.02, 0.03, 0.04, 0.05])
    assert not any(s.on_frames for s in steps)
    st = vg.stepper.stats
    assert (st.slots, st.steps, st.deadline_steps, st.frame_steps) == (5, 5, 5, 0)
    assert vg.outputs()[-1]["AOA_Quality"] == 4


def test_frame_mode_steps_on_the_frame_that_completes_the_cycle() -> None:
    vg = VirtualGateway(mode="frame")
    steps = vg.play([STEADY] * 5)
    assert [s.slot for s in steps] == [0, 1, 2, 3, 4]
    assert all(s.on_frames for s in steps)
    # the fourth sensor frame of each cycle (three 10 us gaps after the first, at 30 %)
    assert [s.t for s in steps] == pytest.approx([(k + 0.3) * PERIOD + 3e-5 for k in range(5)])
    assert vg.stepper.stats.frame_steps == 5


def test_frame_mode_votes_a_late_sensor_at_the_deadline() -> None:
    vg = VirtualGateway(mode="frame")
    vg.play([STEADY] * 3)
    frames = vg.frames(STEADY, vg.t_of(3.3))
    steps = vg.feed(frames[:3], until=vg.t_of(4))  # lane 4 late this cycle: not timed out
    assert len(steps) == 1 and not steps[0].on_frames
    assert steps[0].t == pytest.approx(vg.t_of(4)) and steps[0].slot == 3
    assert vg.outputs(steps)[0]["AOA_Valid4"] == 1  # its previous sample is still fresh enough


def test_frames_after_the_slots_step_wait_for_the_next_slot() -> None:
    """At most one step per slot: a second cycle's frames in the same slot are voted at
    the next slot's deadline, not at its start (which would vote one period late)."""
    vg = VirtualGateway(mode="frame")
    vg.play([STEADY] * 3)
    later = ([3.5, 3.3, 3.1, 3.0], [True] * 4)
    frames = vg.frames(STEADY, vg.t_of(3.3)) + vg.frames(later, vg.t_of(3.8))
    steps = vg.feed(frames, until=vg.t_of(5))
    assert [(s.slot, s.on_frames) for s in steps] == [(3, True), (4, False)]
    assert steps[1].t == pytest.approx(vg.t_of(5))
    assert vg.outputs(steps)[1]["AOA_Voted"] == pytest.approx(3.2, abs=0.006)  # the later row


def test_overrun_skips_the_deadlines_passed_and_counts_them() -> None:
    vg = VirtualGateway(mode="timer")
    stepper = vg.stepper
    assert stepper.close(0.0105) is not None
    assert stepper.advance(done=0.0355) == 2  # the work ended past 0.02 and 0.03
    assert (stepper.slot, stepper.deadline) == (3, pytest.approx(0.04))
    assert stepper.stats.missed_deadlines == 2 and stepper.stats.slots == 1
    step = stepper.close(0.0401)
    assert step is not None and step.slot == 3
    assert stepper.stats.longest_gap_s == pytest.approx(0.0296)
    assert stepper.advance(done=0.0402) == 0


def test_a_log_replays_to_the_same_steps() -> None:
    """Two runs of the same frames at the same times: the same steps, byte for byte."""
    scenario = paper_section4(100.0)
    runs = []
    for _ in range(2):
        vg = VirtualGateway(mode="frame")
        vg.play(zip(scenario.values[:800], scenario.validities[:800], strict=True))
        runs.append(
            [(s.slot, s.t, s.on_frames, [bytes(f.data) for f in s.result.frames]) for s in vg.steps]
        )
    assert runs[0] == runs[1] and len(runs[0]) == 800


def reference_outputs(vg: VirtualGateway, scenario) -> list[dict]:  # type: ignore[no-untyped-def]
    """A VoterBank stepped on the scenario's samples as the DBC carries them."""
    encoder = InputEncoder(vg.config, vg.db)
    routes = {}
    for lane, sensor in enumerate(vg.config.variables[0].sensors):
        msg = vg.db.get_message_by_name(sensor.message)
        routes[msg.frame_id] = (lane, msg, sensor)
    bank = VoterBank([vg.config.variables[0].params])
    out = []
    for k in range(len(scenario)):
        values = np.zeros(4)
        valid = np.zeros(4, dtype=bool)
        for frame in encoder.encode(0, scenario.values[k], scenario.validities[k]):
            lane, msg, sensor = routes[frame.arbitration_id]
            d = decode(msg, bytes(frame.data))
            values[lane] = d[sensor.value]
            assert sensor.validity is not None  # the demo's lanes carry their validity
            valid[lane] = int(d[sensor.validity.signal]) in sensor.valid_values
        o = bank.step(values[None, :], valid[None, :], np.array([bool(scenario.reset[k])]))
        out.append(o)
    return out


@pytest.mark.parametrize("mode", ["frame", "timer"])
def test_outputs_carry_exactly_what_the_voter_computes(mode: str) -> None:
    """The paper's section 4 scenario through decode, the stepping core, the bank and the
    encoder, compared cycle by cycle with a VoterBank on the same samples."""
    scenario = paper_section4(100.0)
    vg = VirtualGateway(mode=mode)
    expected = reference_outputs(vg, scenario)
    vg.play(zip(scenario.values, scenario.validities, strict=True))
    decoded = vg.outputs()
    assert len(decoded) == len(expected) == len(scenario)
    assert vg.stepper.stats.frame_steps == (len(scenario) if mode == "frame" else 0)
    resolution = 0.01
    for k, (d, o) in enumerate(zip(decoded, expected, strict=True)):
        where = f"cycle {k} (t={scenario.t[k]:.2f} s)"
        assert abs(d["AOA_Voted"] - o.voted[0]) <= resolution / 2 + 1e-9, where
        assert abs(d["AOA_Faded"] - o.faded[0]) <= resolution / 2 + 1e-9, where
        assert d["AOA_Quality"] == o.quality[0], where
        for i in range(4):
            for name, field in (
                ("Valid", o.valid),
                ("Miscompare", o.miscompare),
                ("Range", o.range),
                ("Flagged", o.flagged),
                ("Osc", o.osc),
            ):
                assert d[f"AOA_{name}{i + 1}"] == int(field[0, i]), f"{where}: {name}{i + 1}"
        assert d["AOA_SplitConfirmed"] == int(o.split_confirmed[0]), where
    # the paper's timeline is in there: signal 2 lost at ~7.6 s
    lost = next(k for k, d in enumerate(decoded) if d["AOA_Valid2"] == 0)
    assert scenario.t[lost] == pytest.approx(7.6, abs=0.15)
    kinds = [(e.signal, e.kind, e.state) for s in vg.steps for e in s.result.events]
    assert (2, "miscompare", "declared") in kinds and (2, "valid", "restored") in kinds


def test_sensor_timeout_gives_validity_0_exactly_after_the_timeout() -> None:
    vg = VirtualGateway(mode="timer")  # the demo's own timeout: 0.03 s, three cycles
    vg.play([STEADY] * 30)  # the last frames at 0.293 s
    timed_out = []
    for _ in range(30):
        (step,) = vg.wait(1)
        timed_out.append((round(step.t, 6), vg.pipeline.stats.timeouts))
    # the steps at 0.31 and 0.32 see samples at most 0.03 s old; at 0.33 they are older
    assert timed_out[:3] == [(0.31, 0), (0.32, 0), (0.33, 4)]
    last = vg.outputs()[-1]
    assert [last[f"AOA_Valid{i}"] for i in range(1, 5)] == [0, 0, 0, 0]
    assert last["AOA_Quality"] == 0
    assert all(last[f"AOA_Flagged{i}"] == 1 for i in range(1, 5))


def test_one_sensor_timing_out_loses_only_its_validity_and_frame_mode_stops_waiting() -> None:
    vg = VirtualGateway(mode="frame")
    vg.play([STEADY] * 30)
    steps = []
    for k in range(30, 80):  # lane 3 falls silent
        frames = vg.frames(STEADY, vg.t_of(k + 0.3))
        steps += vg.feed(frames[:2] + frames[3:], until=vg.t_of(k + 1))
    on_frames = [s.on_frames for s in steps]
    # lane 3 sent last at 0.29302 s: it is waited for until 0.32302 s, so cycles 30 and 31
    # step at their deadline; cycle 32's last frame (0.32303 s) steps without it
    assert on_frames[:2] == [False, False] and all(on_frames[2:])
    last = vg.outputs(steps)[-1]
    assert [last[f"AOA_Valid{i}"] for i in range(1, 5)] == [1, 1, 0, 1]
    assert last["AOA_Quality"] == 3


def test_malformed_and_error_frames_are_counted_and_survived() -> None:
    vg = VirtualGateway(mode="timer")
    aoa1 = vg.db.get_message_by_name("AOA_1_Data").frame_id
    bad = [
        can.Message(arbitration_id=aoa1, data=b"\x01\x02", is_extended_id=False),  # short
        can.Message(arbitration_id=aoa1, data=bytes(8), is_extended_id=False),  # long
        can.Message(arbitration_id=aoa1, is_remote_frame=True, dlc=4, is_extended_id=False),
        can.Message(arbitration_id=aoa1, is_error_frame=True, data=bytes(8), is_extended_id=False),
        can.Message(arbitration_id=aoa1, data=bytes(4), is_extended_id=True),  # other id type
        can.Message(arbitration_id=0x7AB, data=bytes(8), is_extended_id=False),  # unknown
    ]
    vg.play([STEADY] * 40, extra={k: bad for k in range(20, 25)})
    st = vg.pipeline.stats
    assert (st.bad_length, st.remote, st.error_frames, st.unknown_id) == (10, 5, 5, 10)
    assert vg.outputs()[-1]["AOA_Quality"] == 4  # the good frames kept the variable healthy
    status = vg.status()
    assert len(status) == 40  # status_every 1
    assert status[-1]["QV_FramesRejected"] == 15 and status[-1]["QV_BusErrors"] == 5
    assert status[-1]["QV_Cycle"] == 40 and status[-1]["QV_Mode"] == 0


def test_status_every_n_cycles() -> None:
    vg = VirtualGateway(demo_config(status_every=5), mode="frame")
    vg.play([STEADY] * 23)
    status = vg.status()
    assert len(status) == 4 and [s["QV_Cycle"] for s in status] == [5, 10, 15, 20]
    assert status[-1]["QV_Mode"] == 1
    assert sum(s.status_due for s in vg.steps) == 4


def far_off_s2(k: int) -> tuple[list[float], list[bool]]:
    return [3.4, 8.0, 3.0, 2.9], [True] * 4


def test_reload_keeps_voter_state_and_a_bad_config_changes_nothing(tmp_path: Path) -> None:
    path = write_config(tmp_path)
    text = path.read_text()
    vg = VirtualGateway(builder.load(path).config, mode="timer")
    vg.play([far_off_s2(k) for k in range(150)])  # a persistent miscompare of signal 2
    assert vg.outputs()[-1]["AOA_Valid2"] == 0
    old = vg.pipeline
    # the new config changes a parameter: the input timeouts
    path.write_text(text.replace("timeout_s: 0.25", "timeout_s: 0.3"))
    reload = builder.reloader(path, vg.config)
    new = reload()
    swapped = vg.stepper.swap(new.pipeline, new.settings)
    assert swapped.kept == ["AOA"] and swapped.fresh == []
    assert (
        vg.pipeline is new.pipeline and vg.pipeline.config.variables[0].sensors[1].timeout_s == 0.3
    )
    before = vg.outputs()[-1]["AOA_Counter"]
    after = vg.outputs(vg.play([far_off_s2(k) for k in range(50)]))
    # the state went over: signal 2 stays failed (a fresh voter would start with it valid)
    assert all(o["AOA_Valid2"] == 0 and o["AOA_Quality"] == 3 for o in after)
    assert vg.stepper.stats.steps == 200  # one cycle count across the reload
    # and the output frames' rolling counter rolls on, no jump at the reload
    counters = [before] + [o["AOA_Counter"] for o in after]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters)), counters

    # a bad config is refused with a line naming the key; the running one goes on
    path.write_text(text.replace("rate_hz: 100", "rate_hz: -5"))
    with pytest.raises(ConfigError, match="rate_hz"):
        reload()
    assert vg.pipeline is new.pipeline and old is not new.pipeline


def test_reload_with_another_rate_takes_effect_from_the_next_slot() -> None:
    vg = VirtualGateway(mode="timer")
    vg.play([STEADY] * 10)
    assert vg.stepper.deadline == pytest.approx(0.11)
    new = builder.build(config_at_rate(50.0))
    vg.stepper.swap(new.pipeline, new.settings)
    vg.stepper.close(0.11)
    vg.stepper.advance(0.11)
    assert vg.stepper.deadline == pytest.approx(0.13)  # 20 ms periods from here on


def test_carry_state_per_variable() -> None:
    params = demo_config().variables[0].params
    old = VoterBank([params, params])
    for _ in range(50):  # lane 1 ("B") sees signal 2 far off
        old.step(np.array([[1, 1, 1, 1], [3.0, 9.0, 3.1, 3.05]]), np.ones((2, 4), bool), [0, 0])
    new = VoterBank([params, params])
    kept = carry_state(old, ["A", "B"], new, ["B", "C"])
    assert kept == ["B"]
    state = new.state
    assert state.voted[0] == pytest.approx(old.state.voted[1])
    assert state.voted[1] == 0.0  # "C" starts fresh


def test_time_at_quality_below_4_and_the_longest_gap() -> None:
    vg = VirtualGateway(mode="timer")
    vg.play([STEADY] * 50)  # quality 4 once the flagged window is full
    healthy = vg.stepper.quality_below_4_s()["AOA"]
    assert healthy < 0.2  # the start-up: no sample before the first frames
    vg.wait(100)  # every sensor silent for a second: quality 0 after the timeout
    below = vg.stepper.quality_below_4_s()["AOA"]
    assert below - healthy == pytest.approx(1.0 - 0.04, abs=0.011)
    assert vg.stepper.quality_below_4_s(now=vg.t_of(200))["AOA"] == pytest.approx(below + 0.5)
    assert vg.stepper.stats.longest_gap_s == pytest.approx(PERIOD)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(["feed", "step", "ask"]), st.integers(0, 3), st.floats(0, 0.02)),
        max_size=80,
    )
)
def test_ready_answers_as_its_definition_after_any_frames_and_steps(actions) -> None:  # type: ignore[no-untyped-def]
    """Pipeline.ready keeps counters so that it costs nothing per frame; whatever the
    frames, steps and times, it answers what its definition says: something fresh, and
    no lane still expected (newest sample, or the start for one never heard, younger than
    its timeout) without a sample since the last step."""
    vg = _READY_RIG
    p = builder.build(vg.config, mode="frame").pipeline
    p.expect_from(0.0)
    frames = vg.encoder.encode(0, *STEADY)
    t = 0.0
    for action, lane, dt in actions:
        t += dt
        if action == "feed":
            p.feed(frames[lane], t)
        elif action == "step":
            p.step(t)
        expected_until = np.where(np.isneginf(p.t_last), 0.0, p.t_last) + p.timeout
        want = bool(p.fresh.any()) and not bool((~p.fresh & (t <= expected_until)).any())
        assert p.ready(t) == want, (action, lane, t)


_READY_RIG = VirtualGateway(mode="frame")
