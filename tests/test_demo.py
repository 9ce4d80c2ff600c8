"""``quadvote demo``: what it tells, on the stepping core with a virtual clock.

The summary (stdout) is built from a :class:`gateway.tools.demo.timeline.Timeline`; a
virtual run of the embedded scenario gives the same timeline on any machine, so
these tests pass under any load. One test (marker ``realtime``) plays the live
demo and checks that what it says about real time is true of the run it made.
"""

from __future__ import annotations

import dataclasses
import io
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from kit import ROOT

from gateway.cli import main
from gateway.cli.demo import SPEED_DEFAULT
from gateway.daemon.builder import build
from gateway.files.config import default_config
from gateway.tools.demo import paper
from gateway.tools.demo.calibrate import Calibration, calibrate
from gateway.tools.demo.machine import Blame, Sample, attribute, busiest, read_stat, windows
from gateway.tools.demo.reasons import LANE_REASONS, VARIABLE_REASONS, label, lane_status
from gateway.tools.demo.summary import summary
from gateway.tools.demo.timeline import (
    Cycle,
    Timeline,
    check_real_time,
    expected_inputs,
    run_virtual,
)
from gateway.tools.demo.view import WIDE, LogFeed, Progress, Terminal, render
from gateway.tools.simulate import Simulation, parse_scenario
from gateway.voter import VoterOutput
from gateway.voter.roles import FLAG, ROLES

PERIOD = 0.01


@dataclasses.dataclass
class Run:
    gw: Any
    sim: Simulation
    frames: list
    timeline: Timeline

    @property
    def origin(self) -> float:
        return self.sim.spec.start_s

    def text(self, **kw: Any) -> str:
        return summary(self.timeline, self.sim.fault_intervals(), header="test", **kw)


def virtual(spec: Any = None, duration_s: float | None = None) -> Run:
    """The demo's scenario (or ``spec``) on the embedded config, on a virtual clock."""
    gw = build(default_config())
    base = spec or paper.paper_scenario()
    spec = dataclasses.replace(base, phase_s=PERIOD / 2)
    if duration_s is not None:
        spec = dataclasses.replace(spec, duration_s=duration_s)
    sim = Simulation(spec, gw.config, gw.db)
    frames = list(sim.frames())
    return Run(gw, sim, frames, run_virtual(gw, frames, sim.spec.start_s, sim.n_cycles))


@pytest.fixture(scope="module")
def run() -> Run:
    return virtual()


@pytest.fixture(scope="module")
def text(run: Run) -> str:
    return run.text(width=100)


def rows(text: str) -> list[tuple[float, str, str]]:
    """The narrative's rows: (time, the paper's time, the text joined over its lines)."""
    out: list[list[Any]] = []
    inside = False
    for line in text.splitlines():
        if line.lstrip().startswith("time/s"):
            inside = True
            continue
        if inside and not line.strip():
            break
        if not inside:
            continue
        m = re.match(r"^\s*(\d+\.\d\d) +(\S*) {2}(.*)$", line)
        if m and not line.startswith(" " * 18):
            out.append([float(m.group(1)), m.group(2), m.group(3)])
        else:
            out[-1][2] += " " + line.strip()
    return [(t, p, s) for t, p, s in out]


def find(text: str, start: str) -> tuple[float, str, str]:
    hits = [r for r in rows(text) if r[2].startswith(start)]
    assert hits, f"no row starting {start!r}"
    return hits[0]


# -- the story ------------------------------------------------------------------------


def test_the_embedded_scenario_is_the_repositorys() -> None:
    assert paper.SCENARIO.read_bytes() == (ROOT / "config/scenarios/paper.yaml").read_bytes()


def test_each_event_beside_the_papers_time(text: str) -> None:
    t, p, s = find(text, "S2 persistent miscompare fault declared")
    assert p == "7.6" and abs(t - 7.6) <= paper.TOLERANCE_S
    assert "validity lost" in s and "quality 3, voted 3.00" in s
    t, p, s = find(text, "S2 instantaneous miscompare")
    assert (t, p) == (4.5, "4.5") and "no fault declared" in s
    t, p, s = find(text, "S2 validity restored")
    assert p == "21.5" and "healing time has passed since its fault cleared at 11.42 s" in s
    t, p, s = find(text, "S3 persistent miscompare fault declared")
    assert p == "~17.5" and "quality 2" in s and "the paper's text says quality 3" in s
    inputs = [s for _, _, s in rows(text) if s.startswith("input:")]
    assert inputs[0].startswith("input: S2 spikes by +3.00 until 4.60 s")
    assert any("oscillates, amplitude 2.5 at 1 rad/s" in s and "4 to 49 rad/s" in s for s in inputs)
    assert "The paper's times: 9 of the 9 it gives met within 0.3 s." in text


def test_the_two_valid_rule_explains_the_healthy_signal(text: str) -> None:
    t, p, s = find(text, "S4 persistent miscompare fault declared")
    assert p == "~36" and abs(t - 36.0) <= paper.TOLERANCE_S
    assert "by the two-valid rule (§2.3.2): S2 and S4 were the only valid signals" in s
    assert re.search(r"its own filter was 1\.\d{3}, below ON 1\.5", s)
    s2_last = [r for r in rows(text) if r[2].startswith("S2 persistent miscompare fault declared")]
    assert "two-valid" not in s2_last[-1][2] and "its filter passed ON" in s2_last[-1][2]


def test_the_two_valid_rule_comes_from_the_voter_state_not_the_clock() -> None:
    """Saturate S2 two seconds earlier: the rule is told where the voter applied it."""
    data = yaml.safe_load(paper.SCENARIO.read_text())
    s2 = data["variables"]["AOA"]["sensors"][1]["faults"]
    s2[-1]["start_s"] = 33.0
    r = virtual(parse_scenario(data, "<earlier saturation>", Path(".")))
    text = r.text(width=100)
    k = max(r.timeline.causes)  # the last step that declared a miscompare: S2 and S4
    causes = dict((c.signal, c) for _, c in r.timeline.causes[k])
    assert set(causes) == {2, 4} and 33.0 < k * PERIOD < 35.0
    rule = [sig for sig, c in causes.items() if c.partner is not None and not c.own]
    assert len(rule) == 1  # here S4's own filter trips first and S2 fails with it
    for sig, cause in causes.items():
        rows_ = [r for r in rows(text) if r[2].startswith(f"S{sig} persistent miscompare")]
        t, _, s = rows_[-1]
        assert t == pytest.approx(k * PERIOD)
        if sig in rule:
            assert f"by the two-valid rule (§2.3.2): S{cause.partner} and S{sig}" in s
        else:
            assert f"its filter passed ON ({cause.filt:.3f} > 1.5)" in s


def test_the_end_says_a_reset_is_next_and_how_to_send_one(text: str) -> None:
    end = " ".join(text[text.index("AOA ends at quality 0") :].split(" "))
    flat = " ".join(end.split())
    assert "frozen at 6.45" in flat and "A Reset is what the paper expects next" in flat
    # the Reset frame of the DBC, as cansend takes it: QV_Reset is 0x0A0, bit 0 ResetAll
    assert "cansend vcan0 0A0#01   (QV_Reset.QV_ResetAll = 1)" in end
    assert "cansend vcan0 0A0#02   (QV_Reset.QV_Reset_AOA = 1)" in end
    assert "acts on the rising edge of its signal (send 0A0#00 before the next one)" in flat
    assert "at most one per 1 s per variable" in flat


def test_a_virtual_run_says_so(text: str) -> None:
    assert "Clock: virtual (--virtual)" in text and "Real time" not in text


def test_the_summary_fits_its_width(run: Run) -> None:
    for width in (80, 100, 160):
        lines = run.text(width=width).splitlines()
        too_long = [x for x in lines if len(x) > width and not x.startswith("    cansend")]
        assert not too_long, too_long[:3]


def test_summary_on_stdout_and_nothing_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--virtual"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("quadvote demo: the section 4 test of Oliveira & Galvão")
    assert "What happened" in out and "AOA ends at quality 0" in out
    assert err == ""


# -- why a lane is out of the vote ---------------------------------------------------------


def test_reasons_are_the_role_tables_flags() -> None:
    flags = {r.name for r in ROLES if r.kind == FLAG and r.source == "voter"} - {"valid"}
    # a restart after an outage (R-D-21) takes no lane out of the vote: not a reason
    flags -= {"reacquired"}
    assert {r.name for r in LANE_REASONS + VARIABLE_REASONS} == flags
    labels = [label(r) for r in LANE_REASONS + VARIABLE_REASONS]
    assert len(set(labels)) == len(labels) and all(labels)
    assert label(ROLES[[r.name for r in ROLES].index("inst")]) == "instantaneous miscompare"


def every_flag_on(run: Run) -> Cycle:
    c = run.timeline.cycle(100)
    assert c is not None
    out = {f.name: np.array(getattr(c.out, f.name)) for f in dataclasses.fields(VoterOutput)}
    for role in LANE_REASONS + VARIABLE_REASONS:
        out[role.name] = np.ones_like(out[role.name], dtype=bool)
    return dataclasses.replace(c, out=VoterOutput(**out))


def test_every_flag_of_the_table_is_shown(run: Run) -> None:
    status = lane_status(every_flag_on(run), run.timeline, 0, 2)
    assert {r.name for r in status.reasons} == {r.name for r in LANE_REASONS + VARIABLE_REASONS}


def test_an_instantaneous_miscompare_and_a_healing_lane(run: Run) -> None:
    """The states the old view could not explain: "quality 3 ... faults: none" (S2's
    spike) and "quality 2, valid 1011, faults: none" (S2 healing, S3 at a peak)."""
    c = run.timeline.cycle(450)
    assert c is not None and int(c.out.quality[0]) == 3
    s2 = lane_status(c, run.timeline, 0, 1)
    assert not s2.voted and [r.name for r in s2.reasons] == ["inst"]
    k = next(k for k in range(1300, 1700) if run.timeline.output("inst")[k, 0, 2])
    c = run.timeline.cycle(k)
    assert c is not None and int(c.out.quality[0]) == 2
    assert "".join(str(int(b)) for b in c.out.valid[0]) == "1011"
    s2, s3 = (lane_status(c, run.timeline, 0, i) for i in (1, 2))
    assert [r.name for r in s2.reasons] == ["healing"] and s2.reasons[0].detail == "back at 21.42 s"
    assert [r.name for r in s3.reasons] == ["inst"]


def test_a_held_sample_names_its_cause() -> None:
    data = yaml.safe_load(paper.SCENARIO.read_text())
    s1 = data["variables"]["AOA"]["sensors"][0]["faults"]
    s1.append({"kind": "invalid", "start_s": 1.0, "end_s": 1.05})
    s1.append({"kind": "dropout", "start_s": 2.0, "end_s": 2.1})
    r = virtual(parse_scenario(data, "<held>", Path(".")), duration_s=3.0)
    bit0 = r.timeline.cycle(101)
    timed_out = r.timeline.cycle(206)  # 3 cycles' timeout after the last frame at 1.995 s
    assert bit0 is not None and timed_out is not None
    held = [x for x in lane_status(bit0, r.timeline, 0, 0).reasons if x.name == "held"]
    assert held and held[0].detail == "validity bit 0"
    held = [x for x in lane_status(timed_out, r.timeline, 0, 0).reasons if x.name == "held"]
    assert held and held[0].detail == "timed out"


# -- the live view ----------------------------------------------------------------------------


@pytest.mark.parametrize("width", [40, 80, 119, 160])
def test_the_view_fits_the_terminal(run: Run, width: int) -> None:
    k = next(k for k in range(1300, 1700) if run.timeline.output("inst")[k, 0, 2])
    c = run.timeline.cycle(k)
    assert c is not None
    lines = render(c, run.timeline, width, Progress(4.0, run.timeline.slots))
    assert all(len(line) <= width - 1 for line in lines)
    text = "\n".join(lines)
    if width >= 80:
        assert "S3  input" in text and "OUT: instantaneous miscompare" in text
        assert "OUT: healing (back at 21.42 s)" in text
    if width >= WIDE:  # the wide layout adds the paper's sections and a legend
        assert "§2.3.2" in text and "quality: how many signals the vote used" in text


def test_the_view_redraws_in_place() -> None:
    stream = io.StringIO()
    term = Terminal(stream, tty=True)
    term.draw(["a" * 70, "b", "c"], 80)
    stream.truncate(0), stream.seek(0)
    term.draw(["x", "y"], 80)
    assert stream.getvalue() == "\x1b[3F\x1b[2Kx\n\x1b[2Ky\n\x1b[2K\n\x1b[1F"
    stream.truncate(0), stream.seek(0)
    term.draw(["z"], 40)  # the terminal shrank: "x" and "y" still take a row each
    assert stream.getvalue().startswith("\x1b[2F")
    term._drawn = ["w" * 70]
    stream.truncate(0), stream.seek(0)
    term.draw([], 40)  # a 70-column line wrapped into two rows of a 40-column terminal
    assert stream.getvalue().startswith("\x1b[2F")


def test_the_log_form_of_the_view(run: Run) -> None:
    lines = LogFeed(run.timeline).lines()
    spike = [line for line in lines if line.startswith("t=  4.50 s")]
    assert spike == [
        "t=  4.50 s  AOA  inputs 3.40 6.20 3.00 2.90  voted 3.00  quality 3  valid 1111"
        "  S2 out: instantaneous miscompare"
    ]
    assert any("[S4 valid lost" in line or "S4 miscompare declared" in line for line in lines)


# -- real time -------------------------------------------------------------------------------


def stalled(r: Run, first: int, cycles: int, late: float) -> Iterator[tuple[Any, float]]:
    """The run's frames with those of ``cycles`` cycles from ``first`` on ``late`` seconds
    late, as a machine that stalled would deliver them (in time order)."""
    t0, t1 = r.origin + first * PERIOD, r.origin + (first + cycles) * PERIOD
    moved = [(m, t + late if t0 <= t < t1 else t) for m, t in r.frames]
    return iter(sorted(moved, key=lambda mt: mt[1]))


class Stats:
    overruns = 0
    late_cycles = 0


def test_an_on_time_run_keeps_real_time() -> None:
    r = virtual(duration_s=15.0)
    expected = expected_inputs(r.gw, r.frames, r.origin, r.sim.n_cycles)
    rt = check_real_time(r.timeline, expected, speed=4.0, stats=Stats(), timeouts=0, wall_s=3.75)
    assert rt.kept and rt.off == 0
    text = r.text(width=100, realtime=rt)
    assert "Real time: kept at 4x. Each of the 1500 cycles voted its own sensor frames" in text


def test_a_stalled_run_says_it_did_not_keep_real_time() -> None:
    r = virtual(duration_s=15.0)
    gw = build(default_config())
    # S3 oscillates from 12.5 s: each cycle's values differ, a stale one shows
    live = run_virtual(gw, stalled(r, 1300, 10, 2.5 * PERIOD), r.origin, r.sim.n_cycles)
    live.stepped[1200] = False  # and one slot skipped, as after an overrun
    expected = expected_inputs(r.gw, r.frames, r.origin, r.sim.n_cycles)
    rt = check_real_time(live, expected, speed=50.0, stats=Stats(), timeouts=0, wall_s=1.0)
    assert rt.skipped == [1200] and len(rt.stale) >= 10 and min(rt.stale) == 1300
    calib = Calibration(200, cost_s=0.0004, wake_s=0.0001, period_s=PERIOD)
    text = summary(
        live, r.sim.fault_intervals(), header="t", realtime=rt, calibration=calib,
        reference=r.timeline, width=100,
    )  # fmt: skip
    flat = " ".join(text.split())
    assert f"could not keep real time for {rt.off} of 1500 cycles" in flat
    assert "1 slots got no vote at all" in flat and "voted late or stale frames" in flat
    assert "from the first of them on (cycle 1201, t = 12.00 s)" in flat
    assert "so it holds about 10x. Try --speed 10, or --virtual." in flat
    assert "What the live run did" in text and "What the gateway does when it keeps time" in text
    # a run at a speed the calibration says holds, that still broke: stalls, not cost
    text = summary(
        live, r.sim.fault_intervals(), header="t", realtime=rt, reference=r.timeline,
        calibration=Calibration(200, cost_s=0.00001, wake_s=0.00001, period_s=PERIOD),
    )  # fmt: skip
    assert "the machine stalled (it is busy), and a lower --speed may not help" in text
    # a stall longer than the sensors' timeout: flagged faults the scenario never makes
    long = run_virtual(build(default_config()), stalled(r, 1300, 20, 0.1), r.origin, 1500)
    rt = check_real_time(long, expected, speed=4.0, stats=Stats(), timeouts=9, wall_s=4.0)
    text = summary(long, r.sim.fault_intervals(), header="t", realtime=rt, reference=r.timeline)
    flat = " ".join(text.split())
    assert "Not in the timeline on a virtual clock: flagged fault." in flat
    assert "frames came later than their timeout while the machine stalled" in flat


def test_a_stale_cycle_says_whether_the_sensors_or_the_loop_were_late() -> None:
    """The player's send times tell the two apart: a stale slot one of whose frames was
    sent after its deadline is the sensors' lateness; the others the loop's."""
    r = virtual(duration_s=15.0)
    live = run_virtual(build(default_config()), stalled(r, 1300, 10, 2.5 * PERIOD), r.origin, 1500)
    expected = expected_inputs(r.gw, r.frames, r.origin, r.sim.n_cycles)
    margin = np.full(1500, PERIOD / 2 / 2.0)  # every frame sent at its time, at 2x
    margin[1300:1304] = -0.0002  # four slots' frames sent after their deadlines
    rt = check_real_time(
        live, expected, speed=2.0, stats=Stats(), timeouts=0, wall_s=7.5,
        send_margin=margin, send_late_s=0.0027,
    )  # fmt: skip
    assert rt.timed_sends and rt.sent_late == [k for k in rt.stale if 1300 <= k < 1304]
    took = len(rt.stale) - len(rt.sent_late)
    assert len(rt.sent_late) == 4 and took > 0
    flat = " ".join(summary(live, r.sim.fault_intervals(), header="t", realtime=rt).split())
    assert (
        "in 4 of them a sensor frame was sent after its cycle's deadline (the sensors' player "
        "woke up late: at worst 2.7 ms after a frame's time, where a frame has 2.50 ms before "
        f"its deadline), in {took} the frames were on the bus in time and the loop took them "
        "after the deadline"
    ) in flat
    # without the send times nothing is said about who was late
    rt = check_real_time(live, expected, speed=2.0, stats=Stats(), timeouts=0, wall_s=7.5)
    assert not rt.timed_sends and "sensors' player" not in summary(
        live, r.sim.fault_intervals(), header="t", realtime=rt
    )


def test_an_interrupted_run_is_checked_as_far_as_it_went() -> None:
    r = virtual(duration_s=15.0)
    half = Timeline(r.gw, r.sim.n_cycles)
    for k in range(600):  # the first 6 s were played, then Ctrl-C
        c = r.timeline.cycle(k)
        assert c is not None
        half.stepped[k], half.values[k], half.valid_in[k] = True, c.values, c.valid_in
    expected = expected_inputs(r.gw, r.frames, r.origin, r.sim.n_cycles)
    rt = check_real_time(half, expected, speed=4.0, stats=Stats(), timeouts=0, wall_s=1.5, upto=600)
    assert rt.kept and rt.slots == 600


def test_calibration_words() -> None:
    c = Calibration(200, cost_s=0.0004, wake_s=0.0001, period_s=PERIOD)
    assert c.max_speed == pytest.approx(10.0) and c.holds(10.0) and not c.holds(11.0)
    assert c.warning(4.0) is None
    warning = c.warning(50.0)
    assert warning is not None and warning.startswith("--speed 50 asks for a cycle every 0.20 ms")
    assert "holds about 10x" in warning and "--speed 10 or lower" in warning
    assert Calibration(200, 0.004, 0.004, PERIOD).suggest() == 0.6


def test_calibration_measures_a_cost() -> None:
    r = virtual(duration_s=1.0)
    c = calibrate(r.gw.config, r.frames, r.origin, cycles=50)
    assert c.cycles == 50 and c.cost_s > 0 and c.wake_s >= 0 and c.max_speed > 0


@pytest.mark.realtime
def test_the_live_demo_says_whether_it_kept_real_time(
    run: Run, capsys: pytest.CaptureFixture[str]
) -> None:
    """Under any load: what the summary says about real time holds for the run it made.
    Kept: its timeline is the virtual clock's, row for row. Not kept: it says for how
    many cycles, and tells the virtual clock's timeline (the paper's) beside."""
    assert main(["demo", "--no-live"]) == 0
    out, err = capsys.readouterr()
    assert "What happened" not in err and out.startswith("quadvote demo:")
    # the calibration is stated before the run, at the default speed
    assert re.search(r"calibration: the fastest speed this machine held in 200 cycles", err)
    assert f"playing at {SPEED_DEFAULT:g}x" in " ".join(err.split())
    flat = " ".join(out.split())
    if f"Real time: kept at {SPEED_DEFAULT:g}x" in flat:
        assert rows(out) == rows(run.text(width=100))
    else:
        m = re.search(r"could not keep real time for (\d+) of 4000 cycles", flat)
        assert m and int(m.group(1)) > 0
        assert "What the live run did" in out
        assert re.search(
            r"Likely cause of the \d+ late cycles: (host steal|another process's "
            r"CPU|the demo's own cycle cost|not measured)",
            flat,
        )
        assert "The paper's times: 9 of the 9 it gives met within 0.3 s." in out
        if "voted late or stale frames" in flat:  # which was late: the sensors or the loop
            assert re.search(r"in \d+ of them a sensor frame was sent after its cycle's", flat)
    counters = re.search(r"Counters: (\d+) cycles voted", flat)
    assert counters and 0 < int(counters.group(1)) <= 4000
    assert "each equal to the frame sent" in flat


def test_calibration_is_stated_before_the_run() -> None:
    c = Calibration(200, cost_s=0.0004, wake_s=0.0001, period_s=PERIOD)
    said = c.statement(4.0)
    assert said.startswith("calibration: the fastest speed this machine held in 200 cycles")
    assert "about 10x" in said and said.endswith("playing at 4x, within it.")
    assert c.statement(12.0).endswith("playing at 12x, ABOVE it.")


# -- why a run missed real time ---------------------------------------------------------------


def samples(steps: list[tuple[float, float, float]], dt: float = 0.4) -> list[Sample]:
    """Samples every ``dt`` loop seconds (0.1 real s at 4x), each step adding (busy, steal,
    own) CPU seconds to the counters."""
    out, busy, steal, own = [Sample(0.0, 0.0, 0.0, 0.0, 0.0)], 0.0, 0.0, 0.0
    for k, (b, s, o) in enumerate(steps, start=1):
        busy, steal, own = busy + b, steal + s, own + o
        out.append(Sample(k * dt, k * dt / 4, busy, steal, own))
    return out


def test_the_cause_is_measured_around_the_late_cycles_only() -> None:
    quiet, others, stolen = (0.03, 0.0, 0.02), (0.19, 0.0, 0.02), (0.05, 0.08, 0.02)
    trace = samples([quiet, quiet, others, quiet, stolen, quiet])
    late = [(0.85, 0.9)]  # inside the third interval (0.8 to 1.2 on the loop's clock)
    assert windows(trace, late) == [(trace[2], trace[3])]
    kw: dict[str, Any] = dict(cycles=3, cpus=2, loop_cpu_s=0.0003, budget_s=0.00125)
    b = attribute(trace, late, **kw, busiest=("pytest", 2.5), load="7.1 6.0 3.2")
    assert b.kind == "others" and b.others == pytest.approx(1.7) and b.own == pytest.approx(0.2)
    line = b.line()
    assert line.startswith("Likely cause of the 3 late cycles: another process's CPU.")
    assert "other processes kept 1.7 of the 2 CPUs busy (the busiest: pytest, 2.5 s" in line
    assert "this demo 0.2, host steal 0.00; load average 7.1 6.0 3.2" in line
    assert "0.30 ms of CPU (99th percentile) of the 1.25 ms a cycle may take" in line
    b = attribute(trace, [(1.7, 1.75)], **kw)
    assert b.kind == "steal" and b.steal == pytest.approx(0.8)
    assert "host steal (the machine's host ran something else" in b.line()
    # the demo itself: its threads kept the CPUs, nothing else did
    own = samples([(0.09, 0.0, 0.08)] * 3)
    assert attribute(own, [(0.5, 0.6)], **kw).kind == "own"
    # a loop cycle costlier than its bound is the demo's, however little the others used
    kw["loop_cpu_s"] = 0.002
    assert attribute(samples([(0.02, 0.0, 0.005)] * 3), [(0.5, 0.6)], **kw).kind == "own"
    # no samples (no /proc/stat): said, not guessed
    b = attribute([], late, **kw)
    assert b.kind == "unknown" and "not measured" in b.line()


def test_proc_stat_and_the_busiest_process() -> None:
    text = "cpu  100 5 50 900 10 3 2 40 0 0\ncpu0 50 2 25 450 5 1 1 20 0 0\n"
    assert read_stat(text, 100.0) == (pytest.approx(1.6), pytest.approx(0.4))
    assert read_stat("intr 1 2 3\n", 100.0) is None
    before = {1: ("init", 1.0), 7: ("pytest", 10.0), 9: ("quadvote", 3.0)}
    after = {1: ("init", 1.1), 7: ("pytest", 12.5), 9: ("quadvote", 9.0), 11: ("cc1", 0.5)}
    assert busiest(before, after, own=9) == ("pytest", 2.5)


def test_a_missed_run_gives_its_likely_cause_in_one_line() -> None:
    r = virtual(duration_s=15.0)
    live = run_virtual(build(default_config()), stalled(r, 1300, 10, 2.5 * PERIOD), r.origin, 1500)
    expected = expected_inputs(r.gw, r.frames, r.origin, r.sim.n_cycles)
    rt = check_real_time(live, expected, speed=4.0, stats=Stats(), timeouts=0, wall_s=4.0)
    blame = Blame("others", rt.off, 0.0, 1.6, 0.3, 2, 0.0004, 0.00125, ("cc1", 4.0), "6.0 5 4")
    text = summary(live, r.sim.fault_intervals(), header="t", realtime=rt, blame=blame)
    lines = [x for x in text.splitlines() if x.startswith("Likely cause")]
    assert len(lines) == 1 and "another process's CPU" in lines[0]
    assert " ".join(blame.line().split()) in " ".join(text.split())
