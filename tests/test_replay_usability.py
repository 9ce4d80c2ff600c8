"""Replay as a flight-test engineer uses it: gaps crossed at once, Resets on cue, the inputs
beside the vote (and back through ``quadvote vote``), the gateway's own frames in the input,
and the messages of the files python-can and cantools refuse. Virtual time, real files."""

from __future__ import annotations

import csv
import gzip
import io
import json

import can
import numpy as np
import pytest
from kit import BENCH_YAML, ROOT, STEADY, VirtualGateway

from gateway.cli import main
from gateway.core.reset import Cue, ResetSchedule
from gateway.core.stepper import Gap, max_gap_default
from gateway.daemon.builder import load
from gateway.errors import DbcError
from gateway.files.config import load_config
from gateway.files.csvio import OUTPUT_COLUMNS, REPLAY_INPUT_COLUMNS
from gateway.files.logs import read_logs
from gateway.files.logs.write import LogWriter
from gateway.tools.progress import Progress
from gateway.tools.replay import input_decimals
from gateway.tools.sweep.capture import capture

SCENARIOS = ROOT / "config" / "scenarios"
DAY = 86400.0


@pytest.fixture(scope="module")
def paper_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "paper.blf"
    args = ["simulate", str(SCENARIOS / "paper.yaml"), "-c", str(BENCH_YAML), "-o", str(out)]
    assert main(args) == 0
    return out


@pytest.fixture(scope="module")
def paper_frames(paper_log):
    return list(read_logs([paper_log]))


def replay(log, outdir, *extra):
    return main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(outdir), *extra])


def candump(path, frames, channel="can0"):
    with open(path, "w") as f:
        for msg, t in frames:
            ident = (
                f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
            )
            f.write(f"({t:.6f}) {channel} {ident}#{bytes(msg.data).hex().upper()}\n")


def table(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def columns(path):
    head, rows = table(path)
    a = np.array([[float(c) for c in r] for r in rows])
    return {h: a[:, j] for j, h in enumerate(head)}


def with_gap(frames, before_s, after, gap_s):
    """The frames of the first ``before_s`` s, then those of ``after`` (s from the start,
    a pair) moved ``gap_s`` later."""
    t0 = frames[0][1]
    head = [(m, t) for m, t in frames if t - t0 < before_s]
    tail = [(m, t + gap_s) for m, t in frames if after[0] <= t - t0 < after[1]]
    return head + tail


# ------------------------------------------------------------------------------------ gaps


def test_the_stepping_core_crosses_a_30_day_gap_in_constant_time() -> None:
    """259 million slots are jumped, not walked: the steps are those of the frames; the
    slot after the gap is numbered as if the grid had run, its deadline half a period after
    the first frame; the voter starts from power-on."""
    vg = VirtualGateway(mode="timer")
    period, gap_s = vg.period, 30 * DAY
    frames = [f for k in range(200) for f in vg.frames(STEADY, (k + 0.3) * period)]
    frames += [f for k in range(200) for f in vg.frames(STEADY, gap_s + (k + 0.3) * period)]
    gaps: list[Gap] = []
    steps = list(vg.stepper.run(frames, max_gap=1.0, on_gap=gaps.append))
    assert len(steps) == 399  # the last frame's slot is closed by the next frame, none here
    (gap,) = gaps
    assert gap.length_s == pytest.approx(gap_s - 199 * period - 3 * 10e-6 * 3, abs=1e-3)
    assert gap.slots == pytest.approx(gap_s / period - 200, abs=1)
    after = steps[200]
    assert after.slot == pytest.approx(gap_s / period, abs=1)
    assert after.t == pytest.approx(gap_s + 0.8 * period, abs=1e-6)  # half a period on
    assert not gap.carried and vg.stepper.stats.steps == 399


def test_power_on_or_the_state_carried_across_a_gap() -> None:
    """A latched lane fault: forgotten after a gap (power-on), kept with carry."""
    bad = ([3.4, 9.0, 3.0, 2.9], [True] * 4)  # signal 2 far off: miscompare, latched
    results = {}
    for carry in (False, True):
        vg = VirtualGateway(mode="timer")
        p = vg.period
        frames = [f for k in range(600) for f in vg.frames(bad, (k + 0.3) * p)]
        frames += [f for k in range(5) for f in vg.frames(STEADY, DAY + (k + 0.3) * p)]
        steps = list(vg.stepper.run(frames, max_gap=1.0, carry=carry))
        assert steps[599].result.output.miscompare[0, 1]  # declared before the gap
        results[carry] = bool(steps[600].result.output.miscompare[0, 1])
    assert results == {False: False, True: True}


def test_a_two_day_gap_in_a_replay_is_reported_not_filled(paper_frames, tmp_path, capsys):
    log = tmp_path / "two.log"
    candump(log, with_gap(paper_frames, 20.0, (20.0, 25.0), 2 * DAY))
    outdir = tmp_path / "o"
    assert replay(log, outdir) == 0
    d = columns(outdir / "two.AOA.csv")
    assert len(d["t"]) == 2500  # the cycles of the frames, no timed-out rows for the gap
    assert d["t"][2000] == pytest.approx(2 * DAY + 20.0, abs=0.01)
    events = [json.loads(x) for x in (outdir / "two.events.jsonl").read_text().splitlines()]
    (gap,) = [e for e in events if e["kind"] == "gap"]
    assert gap["t"] == pytest.approx(19.99, abs=0.01) and gap["state"] == "power_on"
    assert gap["length_s"] == pytest.approx(2 * DAY, abs=0.02)
    summary = json.loads((outdir / "two.summary.json").read_text())
    assert len(summary["gaps"]) == 1 and summary["max_gap_s"] == max_gap_default(
        load_config(BENCH_YAML)
    )
    assert "1 gaps longer than 1 s crossed (each a power-on; the longest 2.0 days" in (
        capsys.readouterr().out
    )
    # the time at quality below 4 does not count the gap
    assert summary["quality_below_4_s"]["PITCH_RATE"] < 30.0
    # the miscompare of signal 3 (declared at 17.5 s) is forgotten after the power-on ...
    assert d["miscompare3"][1999] == 1 and d["miscompare3"][2000] == 0
    # ... and kept with --carry-state
    carried = tmp_path / "c"
    assert replay(log, carried, "--carry-state") == 0
    assert columns(carried / "two.AOA.csv")["miscompare3"][2000] == 1


def test_max_gap_rule_and_inf(paper_frames, tmp_path):
    config = load_config(BENCH_YAML)  # sensor timeouts 0.03 s: 4 x 0.03 is below 1 s
    assert max_gap_default(config) == 1.0
    log = tmp_path / "short.log"
    candump(log, with_gap(paper_frames, 2.0, (2.0, 3.0), 0.5))  # 0.5 s: voted through
    assert replay(log, tmp_path / "o") == 0
    assert len(columns(tmp_path / "o" / "short.AOA.csv")["t"]) == 350
    assert replay(log, tmp_path / "p", "--max-gap", "0.2") == 0
    assert len(columns(tmp_path / "p" / "short.AOA.csv")["t"]) == 300


def test_sweep_capture_crosses_gaps_and_marks_the_power_on_rows(paper_frames, tmp_path):
    log = tmp_path / "two.log"
    candump(log, with_gap(paper_frames, 20.0, (20.0, 25.0), 2 * DAY))
    gw = load(str(BENCH_YAML))
    inputs = capture(gw, log, "AOA")
    assert inputs.steps == 2500 and inputs.power_on.tolist() == [2000]
    assert inputs.gaps[0]["length_s"] == pytest.approx(2 * DAY, abs=0.02)
    assert inputs.slot[2000] == pytest.approx(2 * DAY / 0.01 + 2000, abs=1)
    assert any("1 gaps longer than 1 s crossed" in w for w in inputs.warnings)
    carried = capture(gw, log, "AOA", carry_state=True)
    assert carried.power_on.size == 0


def test_the_demo_timeline_crosses_a_gap_and_does_not_count_it_skipped() -> None:
    from gateway.tools.demo.timeline import check_real_time, expected_inputs, run_virtual

    vg = VirtualGateway()
    p = vg.period
    frames = [f for k in range(300) if not 100 <= k < 250 for f in vg.frames(STEADY, (k + 0.3) * p)]
    timeline = run_virtual(vg.gw, frames, 0.0, 300)
    assert len(timeline.gaps) == 1 and timeline.in_gap.sum() == timeline.gaps[0].slots > 140

    class Stats:
        overruns = late_cycles = 0

    expected = expected_inputs(vg.gw, frames, 0.0, 300)
    rt = check_real_time(timeline, expected, speed=1.0, stats=Stats(), timeouts=0, wall_s=3.0)
    assert rt.skipped == []


# -------------------------------------------------------------------------------- resets


def test_reset_at_clears_a_latched_fault_through_the_reset_gate(paper_log, tmp_path, capsys):
    outdir = tmp_path / "o"
    assert replay(paper_log, outdir, "--reset-at", "25,25.5", "--reset-variable", "AOA") == 0
    d = columns(outdir / "paper.AOA.csv")
    k = int(np.flatnonzero(d["reset"])[0])
    assert d["t"][k] == pytest.approx(25.0, abs=0.011) and d["reset"].sum() == 1
    assert d["miscompare3"][k - 1] == 1 and d["miscompare3"][k] == 0
    events = [json.loads(x) for x in (outdir / "paper.events.jsonl").read_text().splitlines()]
    resets = [e for e in events if e["kind"] == "reset"]
    assert [(e["variable"], e["state"]) for e in resets] == [("AOA", "applied"), ("AOA", "refused")]
    out = capsys.readouterr().out
    assert "reset at t = 25 s: AOA applied" in out
    assert "reset at t = 25.5 s: AOA refused (rate limit" in out


def test_reset_at_errors_and_late_cues(paper_log, tmp_path, capsys):
    assert replay(paper_log, tmp_path / "o", "--reset-variable", "NOPE", "--reset-at", "1") == 2
    assert "--reset-variable: no variable 'NOPE'" in capsys.readouterr().err
    assert replay(paper_log, tmp_path / "p", "--reset-at", "500", "--stop", "2") == 0
    assert "--reset-at after the last step, not applied: 500 s" in capsys.readouterr().err


def test_a_reset_schedule_hands_each_cue_to_the_first_step_at_or_after_it() -> None:
    schedule = ResetSchedule([Cue(2.0, ("AOA",)), Cue(1.0)])
    assert schedule.pending and schedule.take(0.5) == []
    (first,) = schedule.take(1.0)
    assert first.variables is None and first.peer.source == "replay:reset-at"
    assert [r.variables for r in schedule.take(5.0)] == [("AOA",)] and not schedule.pending


def test_a_scenario_sends_resets_through_the_configs_source(tmp_path):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "duration_s: 12\n"
        "variables:\n"
        "  AOA:\n"
        "    truth: {kind: constant, value: 3.0}\n"
        "    sensors:\n"
        "      - faults: [{kind: bias, start_s: 1, value: 5}]\n"
        "resets:\n"
        "  - {at_s: 8, variables: [AOA]}\n"
        "  - {at_s: 10}\n"
    )
    log = tmp_path / "s.blf"
    assert main(["simulate", str(scenario), "-c", str(BENCH_YAML), "-o", str(log)]) == 0
    faults = json.loads((tmp_path / "s.faults.json").read_text())
    assert [(r["at_s"], r["source"]) for r in faults["resets"]] == [
        (8.0, "QV_Reset.QV_Reset_AOA"),
        (10.0, "QV_Reset.QV_ResetAll"),
    ]
    outdir = tmp_path / "o"
    assert replay(log, outdir) == 0
    events = [json.loads(x) for x in (outdir / "s.events.jsonl").read_text().splitlines()]
    resets = [(round(e["t"]), e["variable"]) for e in events if e["kind"] == "reset"]
    assert resets == [(8, "AOA"), (10, "AOA"), (10, "PITCH_RATE"), (10, "AIRSPEED")]


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ("{at_s: 3, variables: [NOPE]}", "resets[0].variables: 'NOPE' is not a variable"),
        ("{at_s: 3, variables: [AOA, AIRSPEED]}", "no Reset source of"),
        ("{at_s: 30}", "resets[0].at_s: must be before the end of the scenario"),
        ("{at_s: 3, when: 1}", "resets[0].when"),
    ],
)
def test_bad_scenario_resets_are_one_line_errors(tmp_path, capsys, entry, message):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "duration_s: 12\nvariables:\n  AOA:\n    truth: {kind: constant, value: 3.0}\n"
        f"resets:\n  - {entry}\n"
    )
    args = ["simulate", str(scenario), "-c", str(BENCH_YAML), "-o", str(tmp_path / "s.blf")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------- inputs beside the vote


def test_the_replay_csv_holds_the_inputs_and_votes_back_to_the_same_outputs(paper_log, tmp_path):
    """The CSV's input columns fed to ``quadvote vote`` give the replay's own outputs: the
    same flags and quality, the voted value to within the inputs' decimal rounding."""
    outdir = tmp_path / "o"
    assert replay(paper_log, outdir, "--reset-at", "25", "--reset-variable", "AOA") == 0
    head, rows = table(outdir / "paper.AOA.csv")
    assert head == [*OUTPUT_COLUMNS, *REPLAY_INPUT_COLUMNS]  # the fixed columns first
    voted = tmp_path / "voted.csv"
    params = ROOT / "config" / "params" / "aoa.yaml"
    assert main(["vote", "-p", str(params), str(outdir / "paper.AOA.csv"), "-o", str(voted)]) == 0
    again_head, again = table(voted)
    assert again_head == list(OUTPUT_COLUMNS) and len(again) == len(rows) == 4000
    n = len(OUTPUT_COLUMNS)
    a = np.array([[float(c) for c in r[:n]] for r in rows])
    b = np.array([[float(c) for c in r] for r in again])
    values = [OUTPUT_COLUMNS.index(c) for c in ("voted", "faded")]
    flags = [j for j in range(1, n) if j not in values]
    assert np.array_equal(a[:, flags], b[:, flags])
    np.testing.assert_allclose(a[:, values], b[:, values], rtol=0, atol=1e-9)
    # values at the signal's resolution (0.01 deg), never 17 digits; validities 0/1
    s = [head.index(c) for c in ("s1", "s2", "s3", "s4")]
    assert all(len(r[j].split(".")[-1]) <= 2 for r in rows for j in s)
    assert all(len(r[0].split(".")[-1]) <= 9 for r in rows)  # t: to the nanosecond
    assert {r[head.index("v2")] for r in rows} <= {"0", "1"}


def test_input_decimals_follow_scale_and_offset() -> None:
    gw = load(str(BENCH_YAML))
    decimals = input_decimals(gw.config, gw.db)
    assert decimals[0] == [2, 2, 2, 2]  # AOA_n_Value: scale 0.01
    assert all(d is None or 0 <= d <= 15 for row in decimals for d in row)


def test_vote_still_refuses_a_column_it_does_not_know(tmp_path, capsys):
    bad = tmp_path / "in.csv"
    bad.write_text("t,s1,s2,s3,s4,foo\n0,1,1,1,1,0\n")
    params = ROOT / "config" / "params" / "aoa.yaml"
    assert main(["vote", "-p", str(params), str(bad)]) == 2
    assert "in.csv:1: unknown column 'foo'" in capsys.readouterr().err


# ------------------------------------------------------------------ the gateway's own frames


def test_the_gateways_own_frames_in_the_input_are_left_out_or_kept(paper_log, tmp_path, capsys):
    first = tmp_path / "first"
    assert replay(paper_log, first, "--stop", "5", "--format", "log") == 0
    capsys.readouterr()
    again = tmp_path / "again"
    assert replay(first / "paper.log", again) == 0
    summary = json.loads((again / "paper.summary.json").read_text())
    assert summary["own_frames"] == {k: 500 for k in ("0x300", "0x301", "0x302", "0x3F0", "0x3F2")}
    assert "0x300" not in summary["unknown_ids"]
    out_ids = [m.arbitration_id for m, _ in read_logs([again / "paper.log"])]
    assert out_ids.count(0x300) == 500  # one stream: the new replay's own
    assert "2500 input frames with the gateway's own output ids" in capsys.readouterr().out
    # the first replay's outputs are the second one's, cycle for cycle
    assert (first / "paper.AOA.csv").read_bytes() == (again / "paper.AOA.csv").read_bytes()
    kept = tmp_path / "kept"
    assert replay(first / "paper.log", kept, "--keep-own-frames") == 0
    out_ids = [m.arbitration_id for m, _ in read_logs([kept / "paper.log"])]
    cycles = json.loads((kept / "paper.summary.json").read_text())["cycles"]
    assert out_ids.count(0x300) == 500 + cycles  # both streams (the old one's last frame
    assert cycles == 501  # closes one more slot: kept frames are frames of the log)
    assert "kept in the output log" in capsys.readouterr().out


def test_a_sensor_id_on_two_channels_is_warned(paper_frames, tmp_path, capsys):
    a, b = tmp_path / "a.log", tmp_path / "b.log"
    candump(a, paper_frames[:400], "can0")
    candump(b, [(m, t + 0.0001) for m, t in paper_frames[:400]], "can1")
    assert main(["replay", str(a), str(b), "-c", str(BENCH_YAML), "-o", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "input ids on more than one channel" in err and "can0 and can1" in err
    assert "--channel" in err
    assert replay(a, tmp_path / "p") == 0
    assert "more than one channel" not in capsys.readouterr().err


# ------------------------------------------------------------------------------ smaller


def test_error_frames_keep_channel_class_and_data_in_a_candump_output(tmp_path):
    path = tmp_path / "e.log"
    data = bytes([0, 0, 0x08, 0, 0, 0, 0, 0])
    with LogWriter(path, "log", start=1.7e9) as w:
        w.write(
            can.Message(arbitration_id=0x84, is_error_frame=True, data=data, channel="can1"), 1.7e9
        )
        w.write(
            can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8), channel="can2"),
            1.7e9 + 1,
        )
        plain = can.Message(
            arbitration_id=0x123, is_extended_id=False, data=b"\x01", channel="can1"
        )
        w.write(plain, 1.7e9 + 2)
    assert path.read_text().splitlines()[0] == "(1700000000.000000) can1 20000084#0000080000000000"
    got = [m for m, _ in read_logs([path])]
    assert [(m.is_error_frame, m.channel, m.arbitration_id, bytes(m.data)) for m in got[:2]] == [
        (True, "can1", 0x84, data),
        (True, "can2", 0x40, bytes(8)),
    ]
    assert not got[2].is_error_frame and got[2].arbitration_id == 0x123


def test_lane_cycles_timed_out_do_not_depend_on_the_validity_decoded() -> None:
    """A sensor that goes silent counts the same timed-out lane-cycles whether its last frame
    said valid or invalid."""
    counts = []
    for last_valid in (True, False):
        vg = VirtualGateway(mode="timer")
        row = (STEADY[0], [last_valid] * 4)
        vg.play([row] * 5 + [None] * 20)
        counts.append(vg.pipeline.stats.timeouts)
    assert counts[0] == counts[1] > 0


def test_progress_counts_bytes_of_a_known_total_with_an_eta() -> None:
    out = io.StringIO()
    bar = Progress(True, 2048, desc="replay", stream=out)
    bar.to(1024)
    bar.to(512)  # never backwards
    bar.close()
    text = out.getvalue()
    assert "replay" in text and "2.00k" in text and "<" in text  # total, elapsed<remaining
    assert bar.n == 1024
    silent = io.StringIO()
    Progress(None, 10, stream=silent).close()  # not a terminal: off
    assert silent.getvalue() == ""


def test_bytes_read_grow_to_the_file_size(paper_frames, tmp_path):
    plain, packed = tmp_path / "a.log", tmp_path / "b.log.gz"
    candump(plain, paper_frames)
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    for path in (plain, packed, tmp_path / "c.blf"):
        if path.suffix == ".blf":
            with LogWriter(path, "blf", start=paper_frames[0][1]) as w:
                for m, t in paper_frames:
                    w.write(m, t)
        logs = read_logs([path])
        seen = []
        for k, _ in enumerate(logs):
            if k % 2000 == 0:
                seen.append(logs.bytes_read())
        assert seen == sorted(seen) and 0 < seen[len(seen) // 2] < logs.size
        assert logs.bytes_read() == logs.size == path.stat().st_size


def test_an_ixxat_trc_is_named_with_what_python_can_reads(tmp_path, capsys):
    trc = tmp_path / "x.trc"
    trc.write_text(
        "ASCII Trace IXXAT MiniMon Version 3.2\nStart time: 14.11.2023 22:13:20\n"
        "Nr    Time              ID (hex) Format Flags Dlc Data (hex)\n"
        "1     00:00:00.000       100     Std    Data  2   01 02\n"
    )
    assert replay(trc, tmp_path / "o") == 2
    err = capsys.readouterr().err
    assert f"{trc}:1:" in err and "an IXXAT trace" in err and "1.0 to 2.1" in err
    assert "ValueError" not in err


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            'VERSION ""\n\nBO_ 4096 BIG: 8 X\n SG_ S : 0|8@1+ (1,0) [0|255] "" Y\n',
            "line 3: message BIG has the 11-bit id 0x1000, which needs 29 bits",
        ),
        (
            'VERSION ""\n\nBO_ 256 OK: 8 X\n SG_ S : 0|8@1+ (1,0) [0|255] "" Y\n\n'
            'VAL_ 999 S 0 "a" ;\n',
            "line 6: VAL_ 999 S: a value table for signal S of message id 999",
        ),
    ],
)
def test_a_dbc_cantools_refuses_is_explained_with_its_line(tmp_path, text, expected):
    from gateway.canbus.dbc import load_dbc

    path = tmp_path / "x.dbc"
    path.write_text(text)
    for strict in (True, False):
        with pytest.raises(DbcError) as exc:
            load_dbc(path, strict)
        assert str(exc.value).startswith(f"{path}: cannot load the DBC: {expected}")
