"""The gateway on a real kernel vcan: the daemon as its own process, can-utils around it.

Run by ``tests/bench/run`` (natively where the kernel has vcan, else in a QEMU
guest). The daemon votes the 5 Hz copy of the bench config
(``tests/bench/config/bench5.yaml``): a guest without KVM cannot hold 100 Hz.
Sensors are candump logs written with the project's own codec and played by
``canplayer``; the bus is captured by ``candump -L`` and decoded with the DBC.

Every timing assertion is in the daemon's own steps and counters: the step
counter of its heartbeat (``QV_Cycle``), its skipped deadlines, overruns and
cycles with a backlog (``QV_Status``, ``QV_Health``), the index of the sensor
cycle it voted (a tag frame after each cycle of a log), never in seconds of the
wall: the guest's CPU is an emulated one on a shared host, and a starved guest
must make the bench slower, not wrong. Where the daemon's own counters say it
did not keep its rate (more skipped deadlines than its own rate check allows) a
test cannot judge, and fails saying so (:func:`vcankit.judge`). Each bound says
why it is what it is.
"""

from __future__ import annotations

import itertools
import json
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import vcankit as vk

from gateway.core.scenario import paper_section4
from gateway.files.record import read_events
from gateway.voter import VoterBank

pytestmark = pytest.mark.vcan

#: the paper's section 4 scenario at the VM's 5 Hz, 40 s (its 0.1 s spike at 4.5 s is
#: shorter than a 5 Hz cycle and is not sampled: the voter's own test checks it)
PAPER_S = 40.0
#: the paper's event times: the voter's own test's 0.3 s, plus the two cycles a live
#: frame may take to be voted (the player's phase against the daemon's grid)
PAPER_TOL = 0.3 + 2 * vk.PERIOD
#: steady cycles before the scenario: the miscompare filter (tau 2 s) settles in 5 tau
PREROLL_S = 10.0
PREROLL_STEPS = round(PREROLL_S * vk.RATE_HZ)
#: the paper log's tag frame: each of its cycles followed by one carrying the cycle's index
PAPER_TAG = 0x7F3


@pytest.fixture(scope="module")
def cfg() -> tuple[Any, Any]:
    return vk.load_vm()


#: cycles in a steady log played in a loop: canplayer's restart at the seam costs a few
#: ms, once per 5 s instead of once per cycle
STEADY_CYCLES = 50


def steady_cycle(config: Any, lanes: set[tuple[int, int]] | None = None) -> list[vk.Cycle]:
    rows = vk.steady_rows(config)
    return [vk.Cycle(rows, [[True] * 4 for _ in rows], lanes)] * STEADY_CYCLES


def paper_cycles(config: Any, duration_s: float = PAPER_S) -> list[vk.Cycle]:
    """The paper scenario on AOA's four lanes, the other variables steady."""
    sc = paper_section4(rate_hz=vk.RATE_HZ, duration_s=duration_s)
    rows = vk.steady_rows(config)
    out = []
    for k in range(len(sc)):
        values = [list(sc.values[k]), *rows[1:]]
        valid = [list(sc.validities[k])] + [[True] * 4 for _ in rows[1:]]
        out.append(vk.Cycle(values, valid))
    return out


def aoa(db: Any, frames: list[vk.Frame], since: float = 0.0) -> list[tuple[float, dict]]:
    return [(t, d) for t, d in vk.decode(db, frames, "AOA_Vote") if t >= since]


def mark_time(frames: list[vk.Frame], ident: int, data: bytes = b"\x01") -> float:
    for f in frames:
        if f.msg.arbitration_id == ident and bytes(f.msg.data) == data:
            return f.t
    raise AssertionError(f"no mark {ident:03X}#{data.hex()} in the capture")


#: the daemon's first step can fall inside a burst of sensor frames (an emulated CPU
#: decodes them slowly): lanes not yet seen are invalid, and heal after healing_s (10 s,
#: 50 steps); four times that, in the daemon's steps
COLD_START_STEPS = 200
#: a player's log: its length on a guest starved to a tenth of real time is a hang guard
PLAYER_HANG_S = 900.0


def wait_quality(cap: vk.Capture, db: Any, q: int, steps: int, after: float = 0.0) -> float:
    vote = db.get_message_by_name("AOA_Vote")

    def ok(f: vk.Frame) -> bool:
        if f.msg.arbitration_id != vote.frame_id:
            return False
        return vote.decode(bytes(f.msg.data), decode_choices=False)["AOA_Quality"] == q

    return cap.wait_for(ok, steps, after, what=f"AOA quality {q}").t


# --------------------------------------------------------------------------- 1, 2, 8


@pytest.fixture(scope="module")
def paper_timer(cfg: tuple[Any, Any], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The paper scenario played into a timer-mode daemon; the capture and the times."""
    config, db = cfg
    tmp = tmp_path_factory.mktemp("paper_timer")
    steady, paper = tmp / "steady.log", tmp / "paper.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    vk.write_log(paper, paper_cycles(config), config, db, mark=0x7F1, tag=PAPER_TAG)
    with vk.bench(tmp) as procs:
        cap = procs[0]
        procs.append(vk.player(steady, tmp, loop=True, name="steady"))
        time.sleep(0.5)
        daemon = vk.Daemon(vk.config_vm(tmp), tmp)
        procs.append(daemon)
        wait_quality(cap, db, 4, COLD_START_STEPS)
        cap.wait_steps(PREROLL_STEPS)
        # the scenario's player starts before the steady one stops: no gap in any lane
        # (a canplayer takes a while to start on an emulated CPU); the scenario's first
        # seconds carry the steady values, so the overlap only repeats them
        play = vk.player(paper, tmp, name="paper")
        procs.append(play)
        cap.wait_for(lambda f: f.msg.arbitration_id == 0x7F1, 300, what="the paper log's start")
        procs[1].stop()
        play.proc.wait(PLAYER_HANG_S)
        cap.wait_steps(3)
        rc = daemon.stop()
        frames = cap.frames()
    assert rc == 0, daemon.text()
    return {"frames": frames, "t0": mark_time(frames, 0x7F1), "log": daemon.text(), "tmp": tmp}


def offline_paper(config: Any) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The voter alone on the same inputs: PREROLL_S steady, then the scenario."""
    aoa_params = config.variables[0].params
    sc = paper_section4(rate_hz=vk.RATE_HZ, duration_s=PAPER_S)
    pre = round(PREROLL_S * vk.RATE_HZ)
    values = np.vstack([np.tile(sc.values[0], (pre, 1)), sc.values])
    valid = np.ones(values.shape, dtype=bool)
    outs = VoterBank(aoa_params).run(values, valid, np.zeros(len(values), dtype=bool))[pre:]
    cols = {
        "quality": np.array([o.quality[0] for o in outs]),
        **{f"valid{i + 1}": np.array([o.valid[0, i] for o in outs]) for i in range(4)},
        **{f"mis{i + 1}": np.array([o.miscompare[0, i] for o in outs]) for i in range(4)},
    }
    return sc.t, cols


def voted_rows(db: Any, frames: list[vk.Frame], t0: float) -> list[tuple[int, int, dict]]:
    """For each of the daemon's steps from the scenario's start on: (its step count, the
    newest scenario row it had, its AOA_Vote signals). The row is the last tag frame
    captured before the step's output (one more than the voted one if that tag arrived
    between the step and its send)."""
    vote = db.get_message_by_name("AOA_Vote")
    bs = vk.beats(db, frames)
    out = []
    row, k = -1, 0
    for f in frames:
        m = f.msg
        if m.is_extended_id or m.is_error_frame or m.is_remote_frame:
            continue
        if m.arbitration_id == PAPER_TAG and len(m.data) == 2:
            row = int.from_bytes(bytes(m.data), "little")
        elif m.arbitration_id == vote.frame_id and f.t >= t0 and row >= 0:
            while k < len(bs) and bs[k].t < f.t:
                k += 1
            if k == len(bs):
                break
            out.append((bs[k].steps, row, vote.decode(bytes(m.data), decode_choices=False)))
    return out


def test_paper_scenario_played_in(cfg: tuple[Any, Any], paper_timer: dict) -> None:
    config, db = cfg
    frames, t0 = paper_timer["frames"], paper_timer["t0"]
    n_rows = round(PAPER_S * vk.RATE_HZ)
    # the steps up to the first that had the scenario's last row (after it the sensors
    # are silent, and time out)
    voted = voted_rows(db, frames, t0)
    end = next((k for k, v in enumerate(voted) if v[1] >= n_rows - 1), len(voted) - 1)
    steps = voted[: end + 1]
    bs = vk.beats(db, frames)
    window = [b for b in bs if steps[0][0] <= b.steps <= steps[-1][0]]
    skipped, backlog = vk.judge(window, "the paper scenario's event times")
    # every step of the daemon over the scenario sent its AOA_Vote: one per step, no
    # step without one (its heartbeat's cycle count against the frames)
    counts = [s for s, _, _ in steps]
    assert counts == list(range(counts[0], counts[-1] + 1)), "a step without its output"
    rows = [(r * vk.PERIOD, d) for _, r, d in steps]
    # the events the voter's own section 4 test checks, as the frames show them: the same
    # values in the same order, each at the row the voter alone has it, or up to one row
    # later (a tag frame taken between a step and its send), plus one row for every row
    # the daemon did not vote on its own step up to that point (a skipped slot, or two
    # rows in one slot from a player behind): the voter's persistence and healing count
    # steps, so each such row delays the later events by one; and one row earlier for
    # every step that voted the row of the step before (a slot in which no new row came)
    _, off = offline_paper(config)
    first_step, first_row = steps[0][0], steps[0][1]

    def merged(k: int) -> int:
        step, row, _ = steps[k]
        return max(0, (row - first_row) - (step - first_step))

    def repeated(k: int) -> int:
        step, row, _ = steps[k]
        return max(0, (step - first_step) - (row - first_row) - 1)

    live = {
        "quality": vk.changes(rows, "AOA_Quality"),
        **{f"valid{i}": vk.changes(rows, f"AOA_Valid{i}") for i in (1, 2, 3, 4)},
        **{f"mis{i}": vk.changes(rows, f"AOA_Miscompare{i}") for i in (1, 2, 3, 4)},
    }
    at = {round(t / vk.PERIOD): k for k, (t, _) in enumerate(rows)}  # row -> first step index
    for name, col in off.items():
        k = np.flatnonzero(np.diff(col.astype(int))) + 1
        expected = [(0, float(col[0]))] + [(int(j), float(col[j])) for j in k]
        got = [(round(t / vk.PERIOD), v) for t, v in live[name]]
        assert [v for _, v in got] == [v for _, v in expected], name
        for (rl, _), (re_, _) in zip(got[1:], expected[1:], strict=True):
            late, early = merged(at[rl]), repeated(at[rl])
            assert -early <= rl - re_ <= 1 + late, (name, rl, re_, late, early, skipped, backlog)
    # the paper's narrative, in its own terms (the row a step voted, at 5 Hz), with the
    # same allowance for rows not voted on their own step
    slack = max(max(merged(k), repeated(k)) for k in range(len(steps))) * vk.PERIOD
    q = [v for _, v in live["quality"]]
    assert q[0] == 4 and q[-1] == 0 and set(q) == {0, 2, 3, 4}
    tol = PAPER_TOL + slack
    assert live["mis2"][1][0] == pytest.approx(7.6, abs=tol)  # drift: persistent miscompare
    assert live["valid2"][2][0] == pytest.approx(21.5, abs=tol)  # back after 10 s healing
    assert live["mis3"][1][0] == pytest.approx(17.5, abs=tol)  # slow oscillation: miscompare
    assert 30.0 < live["mis1"][1][0] < 34.0 + slack  # frozen at zero: "a few seconds later"
    first_zero = next(t for t, v in live["quality"] if v == 0)
    assert first_zero == pytest.approx(36.0, abs=tol)  # saturated: both remaining fail
    for name in ("Range", "Flagged", "Osc"):
        assert all(d[f"AOA_{name}{i}"] == 0 for _, d in rows for i in (1, 2, 3, 4)), name
    assert all(d["AOA_SplitSuspected"] == 0 and d["AOA_SplitConfirmed"] == 0 for _, d in rows)


def test_live_equals_replay_in_timer_mode_within_one_cycle(
    cfg: tuple[Any, Any], paper_timer: dict
) -> None:
    # Timer mode steps at deadlines the sensors do not know: a frame that arrives
    # between a step and its send is in the capture before the output but was not
    # voted, and goes into the next step. So: the same events, in the same order,
    # each at the same step or one step apart (the documented tolerance).
    config, db = cfg
    live, offline = vk.replay(config, db, paper_timer["frames"], vk.grid_of(paper_timer["log"]))
    assert len(live) == len(offline) > PAPER_S * vk.RATE_HZ
    # The same tolerance at the start: the daemon's first step may come before it has
    # read a variable's first frames (an emulated CPU decodes a burst slowly), which the
    # capture shows before that step's output, so offline votes them a step earlier
    # (measured: AIRSPEED_Faded 0 then 240 live, 240 offline). The comparison starts
    # at the second step, the initial values included.
    live, offline = live[1:], offline[1:]
    ev_live, ev_off = vk.events(config, db, live), vk.events(config, db, offline)
    names = sorted({name for _, name, _ in ev_live + ev_off})
    assert len(ev_off) > 40  # the scenario's events, on all three variables' signals
    bs = vk.beats(db, paper_timer["frames"])
    vk.judge(bs, "timer mode's steps against the replay")
    late, backlog = bs[-1].late - bs[0].late, bs[-1].backlog - bs[0].backlog
    for name in names:  # per signal: two events one step apart may swap across signals
        a = [(k, v) for k, n, v in ev_live if n == name]
        b = [(k, v) for k, n, v in ev_off if n == name]
        same = [v for _, v in a] == [v for _, v in b] and all(
            abs(x[0] - y[0]) <= 1 for x, y in zip(a, b, strict=True)
        )
        if not same and (late or backlog):
            # frames received before a deadline that the daemon did not take for its slot
            # (a late take cut at its quarter period: a backlog) are voted a slot later
            # than their capture times say, and a lane's value can then differ for a step,
            # not only shift (seen beside a host hog before the late take)
            raise AssertionError(
                f"cannot judge {name} live against the replay within one step: the daemon "
                f"woke late {late} times and ended {backlog} cycles with a backlog in the "
                "run (QV_LateCycles, QV_BacklogCycles)"
            )
        assert [v for _, v in a] == [v for _, v in b], name
        assert all(abs(x[0] - y[0]) <= 1 for x, y in zip(a, b, strict=True)), (name, a, b)


#: steady cycles the frame-mode log begins with: the daemon's first step may come on a
#: partial cycle (a daemon that read its first frames late, on a starved CPU, has
#: stopped expecting the lanes it never heard), which the voter heals in healing_s
#: (10 s) and its filters forget in a few tau (2 s); 20 s, then the compared scenario
LEAD_IN_CYCLES = 100


def test_live_equals_replay_in_frame_mode_exactly(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    # Frame mode steps on the frame that completes a cycle's samples: the offline
    # pipeline, fed the captured input frames and stepped by the same rule, gives
    # every output frame, counters included (nothing depends on where a deadline
    # falls while the sensors send every cycle), from the scenario's first cycle on.
    config, db = cfg
    log = tmp_path / "paper.log"
    cycles = steady_cycle(config) * (LEAD_IN_CYCLES // STEADY_CYCLES)
    vk.write_log(log, [*cycles, *paper_cycles(config, 25.0)], config, db, tag=PAPER_TAG)
    with vk.bench(tmp_path) as procs:
        daemon = vk.Daemon(vk.config_vm(tmp_path, mode="frame"), tmp_path)
        procs.append(daemon)
        play = vk.player(log, tmp_path)
        procs.append(play)
        play.proc.wait(PLAYER_HANG_S)
        daemon.stop()  # before the sensors' silence reaches a timeout: no timing at the edge
        frames = procs[0].frames()
    live, offline = vk.replay(config, db, frames, vk.grid_of(daemon.text()), mode="frame")
    vote = db.get_message_by_name("AOA_Vote").frame_id
    t_scenario = next(
        f.t
        for f in frames
        if f.msg.arbitration_id == PAPER_TAG
        and bytes(f.msg.data) == LEAD_IN_CYCLES.to_bytes(2, "little")
    )
    k0 = sum(f.msg.arbitration_id == vote and f.t < t_scenario for f in frames)
    # exact only where the daemon stepped in every slot: the replay steps in each slot
    # of its grid, and a slot the daemon skipped would be an offline step more
    bs = [b for b in vk.beats(db, frames) if b.t >= t_scenario]
    vk.judge(bs, "frame mode's steps against the replay")
    if bs[-1].skipped != bs[0].skipped:
        raise AssertionError(
            f"cannot judge frame mode's steps against the replay exactly: the daemon skipped "
            f"{bs[-1].skipped - bs[0].skipped} deadlines in the scenario (QV_SkippedDeadlines)"
        )
    assert len(live) - k0 >= 0.9 * 25 * vk.RATE_HZ, (len(live), k0)
    late, backlog = bs[-1].late - bs[0].late, bs[-1].backlog - bs[0].backlog
    if live[k0:] != offline[k0:] and (late or backlog):
        # as in timer mode: frames received before a deadline, not taken for its slot
        raise AssertionError(
            f"cannot judge frame mode's steps against the replay exactly: the daemon woke "
            f"late {late} times and ended {backlog} cycles with a backlog in the scenario "
            "(QV_LateCycles, QV_BacklogCycles)"
        )
    assert live[k0:] == offline[k0:]
    assert "frame mode" in daemon.text()


def test_cantools_decode_reads_the_capture(paper_timer: dict) -> None:
    capture = paper_timer["tmp"] / "capture.log"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "cantools",
            "decode",
            "--single-line",
            str(vk.ROOT / "dbc" / "quadvote.dbc"),
        ],
        stdin=capture.open(),
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    lines = [line for line in out.stdout.splitlines() if ":: AOA_Vote(" in line]
    assert len(lines) > PAPER_S * vk.RATE_HZ
    assert "AOA_Voted: 3.1 deg" in lines[0] and "AOA_Quality: FourSignals" in lines[0]
    assert any("AOA_Quality: NoValidSignal" in line for line in lines[-10:])
    assert any(
        ":: QV_Status(" in line and "QV_Overruns: 0" in line for line in out.stdout.splitlines()
    )
    assert any(
        ":: QV_Health(" in line and "QV_FramesShed: 0" in line and "QV_Disconnects: 0" in line
        for line in out.stdout.splitlines()
    )


# --------------------------------------------------------------------------- 3


def healing_cycles(config: Any, off_cycles: int) -> tuple[int, int]:
    """(cycles from the first invalid input to validity 0, cycles from the first valid
    input back to validity 1) for one lane of AOA, by the voter alone."""
    pre, post = 20, round(30 * vk.RATE_HZ)
    n = pre + off_cycles + post
    values = np.tile([3.4, 3.2, 3.0, 2.9], (n, 1))
    valid = np.ones((n, 4), dtype=bool)
    valid[pre : pre + off_cycles, 1] = False
    outs = VoterBank(config.variables[0].params).run(values, valid, np.zeros(n, dtype=bool))
    v2 = np.array([o.valid[0, 1] for o in outs])
    lost = int(np.flatnonzero(~v2)[0]) - pre
    back = int(np.flatnonzero(v2[pre + off_cycles :])[0])
    return lost, back


#: how long lane 2 stays unplugged, in the daemon's steps: past its timeout (3 steps)
#: and the voter's count to validity 0
UNPLUGGED_STEPS = 25


def test_a_sensor_unplugged_and_back(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    config, db = cfg
    others = vk.all_lanes(config) - {(0, 1)}
    rest, lane2 = tmp_path / "rest.log", tmp_path / "lane2.log"
    vk.write_log(rest, steady_cycle(config, others), config, db)
    vk.write_log(lane2, steady_cycle(config, {(0, 1)}), config, db, mark=0x7F2)
    sensor = db.get_message_by_name("AOA_2_Data").frame_id
    lost_cycles, back_cycles = healing_cycles(config, 50)
    with vk.bench(tmp_path) as procs:
        cap = procs[0]
        procs.append(vk.player(rest, tmp_path, loop=True, name="rest"))
        p2 = vk.player(lane2, tmp_path, loop=True, name="lane2")
        procs.append(p2)
        time.sleep(0.5)
        procs.append(vk.Daemon(vk.config_vm(tmp_path), tmp_path))
        wait_quality(cap, db, 4, COLD_START_STEPS)
        cap.wait_steps(10)
        p2.stop()  # unplugged
        t_off = time.time()
        cap.wait_steps(UNPLUGGED_STEPS)
        back = vk.player(lane2, tmp_path, loop=True, name="lane2b")
        procs.append(back)
        t_on = time.time()
        vote = db.get_message_by_name("AOA_Vote")
        cap.wait_for(
            lambda f: (
                f.msg.arbitration_id == vote.frame_id
                and vote.decode(bytes(f.msg.data), decode_choices=False)["AOA_Valid2"] == 1
            ),
            steps=4 * back_cycles,
            after=t_on,
            what="lane 2 valid again",
        )
        cap.wait_steps(5)
        frames = cap.frames()
    bs = vk.beats(db, frames)
    last = max(f.t for f in frames if f.msg.arbitration_id == sensor and f.t <= t_off)
    first = min(f.t for f in frames if f.msg.arbitration_id == sensor and f.t >= t_on)
    # in the daemon's steps: the step after lane 2's last frame, the step that shows its
    # validity 0; the voter counts from the first step the lane is invalid, which is the
    # first step more than timeout_s (3 cycles) after its last frame
    # (the votes the capture has the heartbeat of: it may end between the two)
    vote_steps = [
        (vk.beat_after(bs, t), d) for t, d in aoa(db, frames, since=last) if t <= bs[-1].t
    ]
    s_last = vote_steps[0][0]
    s_lost = next(b for b, d in vote_steps if d["AOA_Valid2"] == 0)
    skipped, backlog = vk.judge([b for b in bs if s_last.t <= b.t <= s_lost.t], "lane 2's loss")
    timeout_cycles = round(config.variables[0].sensors[1].timeout_s * vk.RATE_HZ)
    # the timeout is the daemon's seconds: a skipped slot passes them without a step (one
    # step fewer); a cycle that ended with frames still queued may have read lane 2's last
    # frame a cycle late (one step more). Both are the daemon's own counts.
    taken = s_lost.steps - s_last.steps + 1
    expected = timeout_cycles + lost_cycles
    seen = (taken, expected, skipped, backlog, s_last, s_lost)
    assert expected - skipped <= taken <= expected + 2 + backlog, seen
    after_lost = [d for b, d in vote_steps if b.steps > s_lost.steps]
    assert all(d["AOA_Quality"] == 3 for d in after_lost[:39])
    after = [(vk.beat_after(bs, t), d) for t, d in aoa(db, frames, since=first) if t <= bs[-1].t]
    s_first = after[0][0]
    s_back = next(b for b, d in after if d["AOA_Valid2"] == 1)
    skipped, backlog = vk.judge([b for b in bs if s_first.t <= b.t <= s_back.t], "lane 2's healing")
    # healing_s (10 s) after the lane's frames return, as the voter alone counts it: in
    # steps, which a skipped slot does not change (the voter counts steps); give or take
    # the step the first frame lands in, and the cycles a backlog let it be read late
    healed = s_back.steps - s_first.steps
    assert -1 - backlog <= healed - back_cycles <= 1 + backlog, (healed, back_cycles, backlog)
    assert back_cycles >= 10 * vk.RATE_HZ
    assert next(d for b, d in after if b.steps == s_back.steps)["AOA_Quality"] == 4


# --------------------------------------------------------------------------- 4


def steady_daemon(
    procs: list[Any], cap: vk.Capture, db: Any, steady: Path, cfg_path: Path, tmp_path: Path
) -> vk.Daemon:
    """The steady log looping on the bench, then the daemon on ``cfg_path``: returned once
    the capture shows it voting at quality 4 (the cold start's healing time is over)."""
    procs.append(vk.player(steady, tmp_path, loop=True))
    time.sleep(0.5)
    daemon = vk.Daemon(cfg_path, tmp_path)
    procs.append(daemon)
    wait_quality(cap, db, 4, COLD_START_STEPS)
    return daemon


def test_link_down_and_up_is_one_outage(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    config, db = cfg
    steady = tmp_path / "steady.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    cfg_path = vk.config_vm(tmp_path)
    resume_s = config.bus.resume_s
    with vk.bench(tmp_path) as procs:
        cap = procs[0]
        daemon = steady_daemon(procs, cap, db, steady, cfg_path, tmp_path)
        cap.wait_steps(5)
        mark = len(daemon.notify.seen)
        t_down = time.time()
        vk.ip_link("down")  # canplayer exits on ENETDOWN; candump -D stays
        # the loop's STATUS= (every second of its clock) says so while the link is down;
        # down for at least 3 s (15 slots), however long the daemon takes to say it
        down_status = daemon.wait_notify("STATUS=", start=mark, contains="bus down")
        time.sleep(max(0.0, 3.0 - (time.time() - t_down)))
        assert daemon.alive()
        vk.ip_link("up")
        # the link is up by now: the resume bound counts from the command's return, not
        # its start (in a starved guest the `ip` process itself can take slots)
        t_up = time.time()
        procs.append(vk.player(steady, tmp_path, loop=True, name="player2"))
        first = cap.wait_for(
            lambda f: f.msg.arbitration_id == 0x300, 50, after=t_up, what="a vote after up"
        )
        cap.wait_steps(10)
        rc = daemon.stop()
    log = daemon.text()
    assert rc == 0, log
    assert "bus down" in down_status, daemon.notify.seen
    # resumed within bus.resume_s of the link coming up, in the daemon's slots: the link
    # is looked at every resume_s / 2 after a step, and the reopened bus sends at the next
    # step. The slot at t_up is the daemon's own grid (its deadlines never drift: slot k
    # ends at origin + (k + 1) periods; the origin from its heartbeats, each at or after
    # its deadline); skipped slots are counted in the slot numbers.
    frames = cap.frames()
    bs = vk.beats(db, frames)
    origin = min(b.t - (b.slot + 1) * vk.PERIOD for b in bs)
    slot_up = int((t_up - origin) // vk.PERIOD)
    b_first = vk.beat_after(bs, first.t)
    within = int(np.ceil(resume_s / vk.PERIOD)) + 1
    before = [b for b in bs if b.t < t_down]
    vk.judge([before[-1], b_first], "the resume after the link came back")
    assert b_first.slot - slot_up <= within, (b_first, slot_up, within)
    assert log.count("interface lost") == 1 and log.count("interface back") == 1, log
    kinds = [e.kind for e in read_events(tmp_path / "record.sqlite")]
    assert kinds.count("bus_lost") == 1 and kinds.count("bus_restored") == 1, kinds
    # every lane timed out during the outage: the voter re-acquires them as at power-on
    # (R-D-21), so the quality is back at 4 within a few steps of the first vote after up,
    # not after the healing time
    rows = aoa(db, frames, since=t_up)
    qualities = [r[1]["AOA_Quality"] for r in rows[:10]]
    assert 4 in qualities, qualities
    # an outage is not a bus error: QV_BusErrors counts error frames, and there were none
    status = [d for t, d in vk.decode(db, frames, "QV_Status") if t >= t_up]
    assert status[-1]["QV_BusErrors"] == 0, status[-1]
    # it is one disconnect, on the health frame: none before the outage, one after it
    health = vk.decode(db, frames, "QV_Health")
    assert [d["QV_Disconnects"] for t, d in health if t < t_down][-1] == 0
    after = [d["QV_Disconnects"] for t, d in health if t >= t_up]
    assert after and set(after) == {1}, after


# --------------------------------------------------------------------------- 5

#: steady steps before the SIGHUP: the same daemon's own baseline of missed slots
HUP_STEADY_STEPS = 25
#: steady windows the SIGHUP drill waits at most for one without a skipped deadline
HUP_WINDOWS = 4

#: a flood lasts this many of the daemon's steps (6 s at 5 Hz); RSS is sampled every
#: half second meanwhile
FLOOD_STEPS = 30


def flood(tmp: Path, cfg: tuple[Any, Any], argv: list[str]) -> dict:
    config, db = cfg
    steady = tmp / "steady.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    # capture only the outputs and the status: candump writing the flood would
    # take the CPU the test is about
    with vk.bench(tmp, filters="300:7F0,3F0:7FD") as procs:  # 0x3F0 and 0x3F2
        cap = procs[0]
        procs.append(vk.player(steady, tmp, loop=True))
        time.sleep(0.5)
        daemon = vk.Daemon(vk.config_vm(tmp), tmp)
        procs.append(daemon)
        wait_quality(cap, db, 4, COLD_START_STEPS)
        cap.wait_steps(5)
        gen = vk.Proc(argv, log=tmp / "cangen.log")
        procs.append(gen)
        t_start = time.time()
        rss = []
        n0 = vk.heartbeats(cap.frames())
        while vk.heartbeats(cap.frames()) - n0 < FLOOD_STEPS or len(rss) < 6:
            time.sleep(0.5)
            rss.append(daemon.rss_kib())
            if time.time() - t_start > vk.STALL_S:
                break  # judged below: the daemon's steps over the flood say what happened
        gen.stop()
        t_end = time.time()
        cap.wait_steps(10)
        rc = daemon.stop()
        frames = cap.frames()
    assert rc == 0, daemon.text()
    return {
        "frames": frames,
        "t": (t_start, t_end),
        "rss": rss,
        "log": daemon.text(),
        "record": tmp / "record.sqlite",
    }


def assert_no_missed_cycle(db: Any, run: dict) -> None:
    t_start, t_end = run["t"]
    bs = vk.beats(db, run["frames"])
    window = vk.between(bs, t_start, t_end)
    # the daemon kept its grid over the flood by its own counters: its skipped deadlines
    # within its own rate check's share (else the flood cannot be judged on this CPU)
    vk.judge(window, "the grid over the flood")
    assert window[-1].steps - window[0].steps >= FLOOD_STEPS - 1, (window[0], window[-1])
    rows = [(t, d) for t, d in vk.decode(db, run["frames"], "AOA_Vote") if t_start <= t <= t_end]
    # one output frame per step of the daemon over the flood, and the rolling counter
    # never skips: a step without its output would show as both
    assert len(rows) >= window[-1].steps - window[0].steps, (len(rows), window[0], window[-1])
    counters = [int(d["AOA_Counter"]) for _, d in rows]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))
    # memory: the flood is ~10^4-10^5 frames/s; anything queued per frame would grow
    # by megabytes a second. RSS after the first second stays within 2 MiB.
    rss = run["rss"]
    assert max(rss[2:]) - rss[1] < 2048, rss


def test_flood_of_foreign_frames(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    # cangen -g 0: as fast as vcan takes them, on an id the gateway does not watch
    # (the kernel's filter drops them before the daemon sees one)
    run = flood(
        tmp_path, cfg, [*vk.OTHER_NODE, "cangen", vk.IFACE, "-g", "0", "-I", "555", "-L", "8"]
    )
    assert_no_missed_cycle(cfg[1], run)
    rows = vk.decode(cfg[1], run["frames"], "AOA_Vote")
    assert all(d["AOA_Quality"] == 4 for _, d in rows[-20:])
    # nothing of the flood reached the daemon: the kernel's filter took it. Cycles with a
    # backlog there may be (measured: 14 in 6 s at host load 10): the kernel's filtering
    # of the flood runs in the guest's softirq, which delays the daemon's reads; where the
    # guest is starved too (beside a host hog) frames of its own sensors may go stale in
    # that backlog and be shed: at most one cycle's input frames for each cycle with a
    # backlog, never the flood (thousands of frames a second)
    health = vk.decode(cfg[1], run["frames"], "QV_Health")
    assert health, run["frames"][-5:]
    last = health[-1][1]
    sensors = [s for v in cfg[0].variables for s in v.sensors]
    per_cycle = len({s.message for s in sensors} | {s.validity.message for s in sensors
                                                    if s.validity is not None})  # fmt: skip
    assert last["QV_FramesShed"] <= per_cycle * last["QV_BacklogCycles"], last


def test_flood_of_a_watched_id(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    # AOA lane 1's id with random payloads, as fast as vcan takes them: more than
    # the daemon can decode, so it must shed and keep its grid
    argv = [*vk.OTHER_NODE, "cangen", vk.IFACE, "-g", "0", "-I", "101", "-L", "4", "-D", "r"]
    run = flood(tmp_path, cfg, argv)
    assert_no_missed_cycle(cfg[1], run)
    # the excess, counted: overload episodes in the log and in the record (one, or a few:
    # shedding from the end of each step can clear the backlog for a second mid-flood,
    # which ends an episode), each with its counts of cycles with a backlog and frames shed
    starts = run["log"].count("more input than a cycle can decode")
    ends = [e.detail for e in read_events(run["record"]) if e.kind == "overload_end"]
    if starts == 0 and not ends:  # a quiet guest decoded the whole flood: none to shed
        health = vk.decode(cfg[1], run["frames"], "QV_Health")
        assert health and health[-1][1]["QV_FramesShed"] == 0, health[-1:]
        return
    assert starts >= 1 and len(ends) in (starts, starts - 1), (starts, ends, run["log"])
    counts = [re.search(r"(\d+) cycles with a backlog, (\d+) frames shed", e) for e in ends]
    assert ends and all(counts), ends
    assert all(int(m[2]) > 0 for m in counts if m), ends
    cycles = sum(int(m[1]) for m in counts if m)
    shed = sum(int(m[2]) for m in counts if m)
    # and on the bus: the health frame's shed count since start covers the episodes'
    # (frames are shed only in an overload; an episode still open at the stop has no end
    # row yet), saturated at the signal's maximum; its backlog cycles since start include
    # the episodes' and those a slow daemon had without shedding
    health = [d for t, d in vk.decode(cfg[1], run["frames"], "QV_Health")]
    assert health[-1]["QV_FramesShed"] >= min(shed, 65535) > 0, (health[-1], ends)
    assert health[-1]["QV_BacklogCycles"] >= min(cycles, 255), (health[-1], ends)
    shed_seen = [int(d["QV_FramesShed"]) for d in health]
    assert shed_seen == sorted(shed_seen)  # a count since start never goes back


# --------------------------------------------------------------------------- 6


@pytest.fixture(scope="module")
def sighup_run(cfg: tuple[Any, Any], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A steady daemon, a lowered range limit and SIGHUP; then SIGKILL and a restart on
    the same record. The capture, the times and the record."""
    config, db = cfg
    tmp = tmp_path_factory.mktemp("sighup")
    steady = tmp / "steady.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    cfg_path = vk.config_vm(tmp)

    def lower_upper(name: str, params: dict) -> None:
        if name == "AOA":
            params["range"]["upper"] = 3.1  # lanes 1 and 2 (3.4, 3.2) now out of range

    with vk.bench(tmp) as procs:
        cap = procs[0]
        daemon = steady_daemon(procs, cap, db, steady, cfg_path, tmp)
        # the daemon's own steady steps, to compare with: a window in which it kept every
        # slot (a starved guest skips one now and then, reload or not: then the next
        # window, a few at most, so that the test judges the reload, not the host)
        for _ in range(HUP_WINDOWS):
            t_steady = time.time()
            cap.wait_steps(HUP_STEADY_STEPS)
            window = [b for b in vk.beats(db, cap.frames()) if b.t >= t_steady]
            if len(window) >= 2 and window[-1].skipped == window[0].skipped:
                break
        vk.config_vm(tmp, params_edit=lower_upper)  # the same file, rewritten
        t_hup = time.time()
        mark = len(daemon.notify.seen)
        daemon.proc.send_signal(signal.SIGHUP)
        daemon.wait_notify("RELOADING=1", start=mark)
        daemon.wait_notify("READY=1", start=mark)
        t_ready = time.time()
        cap.wait_steps(10)
        daemon.stop(signal.SIGKILL)
        t_kill = time.time()
        again = vk.Daemon(cfg_path, tmp, name="daemon2")
        procs.append(again)
        cap.wait_steps(10)
        rc = again.stop()
        frames = cap.frames()
    assert rc == 0, again.text()
    return {
        "frames": frames,
        "t": (t_steady, t_hup, t_ready, t_kill),
        "record": tmp / "record.sqlite",
        "log": daemon.text(),
    }


def test_sighup_takes_effect_without_a_gap_and_sigkill_keeps_the_record(
    cfg: tuple[Any, Any], sighup_run: dict
) -> None:
    db = cfg[1]
    frames = sighup_run["frames"]
    _, t_hup, _, t_kill = sighup_run["t"]
    rows = [(t, d) for t, d in aoa(db, frames, since=t_hup - 1.0) if t <= t_kill]
    range_at = next(t for t, d in rows if d["AOA_Range1"] == 1)
    assert range_at > t_hup
    assert all(d["AOA_Range3"] == 0 and d["AOA_Range4"] == 0 for _, d in rows)
    # no gap in the output: the new config is swapped in between two steps, so the frames
    # keep their counter (a new pipeline once restarted it at 0), and every step of the
    # daemon across the reload sent its output (its heartbeats' cycle count)
    counters = [int(d["AOA_Counter"]) for _, d in rows]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters)), counters
    bs = [b for b in vk.beats(db, frames) if t_hup - 1.0 <= b.t <= t_kill]
    assert len(rows) >= bs[-1].steps - bs[0].steps, (len(rows), bs[0], bs[-1])
    # after SIGKILL and a restart the SQLite record is intact and has both runs
    record = sighup_run["record"]
    with sqlite3.connect(record) as db_conn:
        assert db_conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    kinds = [(e.kind, e.variable, e.signal, e.state) for e in read_events(record)]
    assert ("reload", None, None, None) in [(k, None, None, None) for k, *_ in kinds]
    assert ("range", "AOA", 1, "declared") in kinds
    assert [k for k, *_ in kinds].count("start") == 2
    assert kinds[-1][0] == "stop"  # the second run stopped cleanly; the first never could


def test_sighup_misses_no_slot(cfg: tuple[Any, Any], sighup_run: dict) -> None:
    # By the daemon's own counters: from the heartbeat before the SIGHUP to the first
    # after its READY=1, no deadline skipped and no overrun. Judged only where the same
    # daemon kept every slot in as many steady steps before the SIGHUP: one that skipped
    # there already cannot keep its rate on this CPU, reload or not.
    db = cfg[1]
    t_steady, t_hup, t_ready, _ = sighup_run["t"]
    bs = vk.beats(db, sighup_run["frames"])
    before = [b for b in bs if t_steady <= b.t < t_hup]
    vk.judge(before, "a reload's missed slots")
    steady_lost = before[-1].skipped - before[0].skipped
    if steady_lost:
        raise AssertionError(
            f"cannot judge a reload's missed slots: the daemon skipped {steady_lost} deadlines "
            f"in {before[-1].steps - before[0].steps} steady steps before the SIGHUP"
        )
    after = vk.beat_after(bs, t_ready)
    lost = after.skipped - before[-1].skipped
    overruns = after.overruns - before[-1].overruns
    assert lost == 0 and overruns == 0, (
        f"the reload cost {lost} skipped deadlines and {overruns} overruns "
        f"over {after.steps - before[-1].steps} steps"
    )


# --------------------------------------------------------------------------- 7


def test_bad_frames_are_counted_and_survived(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    config, db = cfg
    steady = tmp_path / "steady.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    bad = [
        "101#1122",  # AOA lane 1, 2 bytes instead of 4
        "101#R",  # a remote frame on a watched id
        "00000101#E803010000000000",  # extended id with a watched number: not ours
        "20000040#0000000000000000",  # an error frame: bus-off (linux/can/error.h)
    ]
    # five of each, 0.3 s apart, from one canplayer (a process per frame, cansend,
    # would take the emulated CPU from the daemon for longer than a sensor timeout)
    bad_log = tmp_path / "bad.log"
    bad_log.write_text(
        "".join(
            f"({0.3 * k + 0.001 * j:.6f}) {vk.IFACE} {f}\n"
            for k in range(5)
            for j, f in enumerate(bad)
        )
    )
    with vk.bench(tmp_path) as procs:
        cap = procs[0]
        daemon = steady_daemon(procs, cap, db, steady, vk.config_vm(tmp_path), tmp_path)
        t_bad = time.time()
        vk.player(bad_log, tmp_path, name="bad").proc.wait(PLAYER_HANG_S)
        cap.wait_steps(10)
        rc = daemon.stop()
        frames = cap.frames()
    assert rc == 0, daemon.text()
    assert sum(f.msg.arbitration_id == 0x101 and f.msg.is_remote_frame for f in frames) == 5
    rows = aoa(db, frames, since=t_bad)
    # outputs keep coming, unchanged: none of these frames is a sample of lane 1; one per
    # step of the daemon
    bs = [b for b in vk.beats(db, frames) if b.t >= t_bad]
    assert len(rows) >= bs[-1].steps - bs[0].steps >= 10, (len(rows), bs[0], bs[-1])
    assert all(d["AOA_Quality"] == 4 and d["AOA_Voted"] == pytest.approx(3.1) for _, d in rows)
    status = [d for t, d in vk.decode(db, frames, "QV_Status") if t >= t_bad]
    # five of each: wrong length and remote are rejected, error frames are bus errors
    assert status[-1]["QV_FramesRejected"] == 10, status[-1]
    assert status[-1]["QV_BusErrors"] == 5, status[-1]
    assert any(d["QV_BusOff"] == 1 for d in status), "a bus-off report never reached a status frame"
    # and counted, on the health frame: five bus-off reports
    health = [d for t, d in vk.decode(db, frames, "QV_Health") if t >= t_bad]
    assert health[-1]["QV_BusOffCount"] == 5, health[-1]


# --------------------------------------------------------------------------- 9

#: AOA lane 3's value in the monitor drill: above the range's upper limit (45 deg)
OUT_OF_RANGE = 60.0
#: the monitor's refresh in the drill (s): a JSON object a second is enough to watch a
#: fault, and costs the emulated CPU the daemon shares little
MONITOR_INTERVAL_S = 1.0
#: the daemon's steps a monitor may take to start and show the gateway (a Python start
#: with cantools and the pipeline on the guest's CPU, as a daemon's: COLD_START_STEPS)
MONITOR_START_STEPS = COLD_START_STEPS
#: the daemon's steps from the fault's first frame to the monitor showing it: the
#: range persistence (0.2 s, one step), the player's overlap with the steady one, and a
#: refresh of the monitor (one object per 5 steps) that may wait for the CPU
MONITOR_FAULT_STEPS = 50


class MonitorJson:
    """``quadvote monitor --json`` on the bench's bus: its objects, read as they come."""

    def __init__(self, procs: list[Any], cfg_path: Path, tmp: Path) -> None:
        self.path, self.err = tmp / "monitor.jsonl", tmp / "monitor.err"
        argv = [sys.executable, "-m", "gateway", "monitor", "-c", str(cfg_path), "--json"]
        argv += ["--interval", str(MONITOR_INTERVAL_S)]
        self.proc = vk.Proc(argv, log=self.path, err=self.err, cwd=str(vk.ROOT))
        procs.append(self.proc)
        self.docs: list[dict] = []
        self._tail = vk.Tail(self.path)

    def read(self) -> list[dict]:
        self.docs += [json.loads(line) for line in self._tail.lines().splitlines() if line.strip()]
        return self.docs

    def wait(self, cap: vk.Capture, pred: Any, steps: int, what: str) -> dict:
        """The first object from now on for which ``pred`` holds, within ``steps`` of the
        daemon's steps (its heartbeats in the capture); the monitor must live meanwhile."""
        start = len(self.read())
        n0 = vk.heartbeats(cap.frames())
        while True:
            for doc in self.read()[start:]:
                if pred(doc):
                    return doc
            start = len(self.docs)
            if not self.proc.alive():
                raise AssertionError(
                    f"the monitor exited ({self.proc.proc.returncode}) before {what}: "
                    f"{self.err.read_text(errors='replace')[-2000:]}"
                )
            if vk.heartbeats(cap.frames()) - n0 > steps:
                last = self.docs[-1] if self.docs else None
                raise AssertionError(f"no monitor object with {what} within {steps} steps: {last}")
            time.sleep(0.5)


def _var(doc: dict, name: str) -> dict:
    return next(v for v in doc["variables"] if v["name"] == name)


def test_monitor_json_shows_the_lane_fault(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    # The engineer's view of a running bench (issue 23): ``quadvote monitor --json`` beside
    # the daemon on the kernel vcan, reading frames only. AOA lane 3 goes out of range;
    # the monitor's objects must say which lane, for which reason, with the gateway's
    # heartbeat healthy, and the monitor must live through it and exit 0 on SIGTERM.
    config, db = cfg
    steady, fault = tmp_path / "steady.log", tmp_path / "fault.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    rows = vk.steady_rows(config)
    bad = [list(r) for r in rows]
    bad[0][2] = OUT_OF_RANGE
    valid = [[True] * 4 for _ in rows]
    vk.write_log(fault, [vk.Cycle(bad, valid)] * STEADY_CYCLES, config, db, mark=0x7F4)
    cfg_path = vk.config_vm(tmp_path)
    with vk.bench(tmp_path) as procs:
        cap = procs[0]
        daemon = steady_daemon(procs, cap, db, steady, cfg_path, tmp_path)
        mon = MonitorJson(procs, cfg_path, tmp_path)

        def healthy(doc: dict) -> bool:
            aoa_ = _var(doc, "AOA")
            return (
                doc["gateway"]["heard"]
                and not doc["gateway"]["silent"]
                and aoa_["quality"] == 4
                and all(lane["valid"] for lane in aoa_["lanes"])
            )

        before = mon.wait(cap, healthy, MONITOR_START_STEPS, "the gateway voting at quality 4")
        # the fault's player starts before the steady one stops: no gap in any lane
        play = vk.player(fault, tmp_path, loop=True, name="fault")
        procs.append(play)
        cap.wait_for(lambda f: f.msg.arbitration_id == 0x7F4, 300, what="the fault log's start")
        procs[1].stop()
        t_fault = time.time()

        def range3(doc: dict) -> bool:
            lane3 = _var(doc, "AOA")["lanes"][2]
            return "range" in lane3["reasons"] and lane3["valid"] is False

        shown = mon.wait(cap, range3, MONITOR_FAULT_STEPS, "AOA lane 3 out for range")
        cap.wait_steps(2 * round(MONITOR_INTERVAL_S * vk.RATE_HZ))  # two more objects
        alive = mon.proc.alive()
        rc_mon = mon.proc.stop()
        rc = daemon.stop()
        frames = cap.frames()
    docs = mon.read()
    errors = mon.err.read_text(errors="replace")
    assert rc == 0, daemon.text()
    # nothing crashed: the monitor ran to the SIGTERM, exited 0, said nothing on stderr,
    # and every object it wrote is whole JSON with no end of its source in it
    assert alive and rc_mon == 0, (rc_mon, errors)
    assert "Traceback" not in errors and "error:" not in errors, errors
    assert docs and not any("ended" in d for d in docs), docs[-1]
    assert all(d["bus"]["bad"] == 0 for d in docs), docs[-1]["bus"]
    # before the fault: four lanes in the vote, no reason on any
    aoa_before = _var(before, "AOA")
    assert [lane["reasons"] for lane in aoa_before["lanes"]] == [[]] * 4, aoa_before
    # the fault as the monitor shows it: lane 3 (and no other) out for range, its input
    # valid (the sensor says so: it is the voter that takes it out), its value the one sent
    aoa_ = _var(shown, "AOA")
    lanes = aoa_["lanes"]
    assert [lane["signal"] for lane in lanes] == [1, 2, 3, 4]
    assert lanes[2]["value"] == pytest.approx(OUT_OF_RANGE, abs=0.01), lanes[2]
    assert lanes[2]["input_valid"] is True and lanes[2]["voted"] is False, lanes[2]
    assert [("range" in lane["reasons"]) for lane in lanes] == [False, False, True, False], lanes
    assert all(lane["valid"] for k, lane in enumerate(lanes) if k != 2), lanes
    assert aoa_["quality"] == 3, aoa_
    assert any(f.startswith("S3 ") and "range" in f for f in aoa_["faults"]), aoa_["faults"]
    # and in its event list (newest first): range events on AOA S3 alone, the newest its
    # declaration (the two players' overlap may have declared and cleared it before)
    ranges = [e for e in shown["events"] if e["kind"] == "range"]
    assert ranges and {(e["variable"], e["signal"]) for e in ranges} == {("AOA", 3)}, ranges
    assert ranges[0]["state"] == "declared" and ranges[0]["text"] == "AOA S3 range declared"
    # the heartbeat healthy in the same object: heard, not silent, younger than the
    # silence bound, the daemon's own counters of a slow step at most what its frames say
    gw = shown["gateway"]
    assert gw["heard"] and not gw["silent"] and gw["restarts"] == 0, gw
    assert gw["period_s"] == pytest.approx(vk.PERIOD) and gw["mode"] == "timer", gw
    assert gw["health_heard"], gw
    # the monitor agrees with the frames: the daemon's own output declared lane 3's range
    # fault after the fault's first frame, and its heartbeat counted the same overruns
    rows_after = aoa(db, frames, since=t_fault)
    assert any(d["AOA_Range3"] == 1 for _, d in rows_after)
    assert all(d["AOA_Range1"] == d["AOA_Range2"] == d["AOA_Range4"] == 0 for _, d in rows_after)
    status = [d for _, d in vk.decode(db, frames, "QV_Status")]
    overruns = {int(d["QV_Overruns"]) for d in status}
    assert gw["counters"]["overruns"] in overruns, (gw["counters"], sorted(overruns))


# --------------------------------------------------------------------------- 10

#: how long vcan1 stays down in the dual-bus drill, in the daemon's steps (3 s at 5 Hz):
#: longer than every sensor timeout (3 steps), so a lane fed by B alone would time out
DUAL_DOWN_STEPS = 15
#: the bus status frame (QV_BusStatus, a page per bus, one page with each heartbeat)
BUS_STATUS_ID = 0x3F3


def bus_pages(db: Any, frames: list[vk.Frame], name: str) -> list[tuple[float, dict]]:
    """Bus ``name``'s pages of the bus status frame captured on bus A (vcan0), decoded."""
    m = db.get_message_by_name("QV_BusStatus")
    page = "AB".index(name)
    out = []
    for f in vk.on(frames, vk.IFACE):
        if f.msg.arbitration_id != BUS_STATUS_ID or f.msg.is_remote_frame:
            continue
        d = m.decode(bytes(f.msg.data), decode_choices=False)
        if d["QV_BusPage"] == page:
            out.append((f.t, d))
    return out


def test_dual_bus_one_link_down_and_up(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    # Redundant buses (issue 24): the daemon on vcan0 (A) and vcan1 (B), every sensor frame
    # sent on both at once by one node (tests/bench/dualnode.py, an ECU with a controller
    # per bus). ``ip link set vcan1 down`` mid-run, then up: the vote goes on from A with no
    # missed step and no quality drop, B is one bus_lost / bus_restored pair, the daemon
    # takes B's frames again within bus.resume_s of the link's return, and each frame
    # counts once (B's copies are A's duplicates) before the cut and after it.
    if (why := vk.missing((vk.IFACE2,))) is not None:
        pytest.skip(f"no second vcan for the dual-bus drill: {why}")
    config, db = cfg
    log = tmp_path / "steady.log"
    vk.write_log(log, steady_cycle(config), config, db)
    cfg_path = vk.config_dual(tmp_path)
    dual, _ = vk.load_vm(cfg_path)
    assert [b.name for b in dual.buses] == ["A", "B"], dual.buses
    resume_s = dual.buses[1].resume_s
    sensor_ids = {
        db.get_message_by_name(s.message).frame_id for v in config.variables for s in v.sensors
    }
    with vk.bench(tmp_path, ifaces=(vk.IFACE, vk.IFACE2)) as procs:
        cap = procs[0]
        node = [sys.executable, str(Path(vk.__file__).with_name("dualnode.py")), str(log)]
        procs.append(vk.Proc([*node, vk.IFACE, vk.IFACE2], log=tmp_path / "node.out"))
        time.sleep(0.5)
        daemon = vk.Daemon(cfg_path, tmp_path)
        procs.append(daemon)
        wait_quality(cap, db, 4, COLD_START_STEPS)
        cap.wait_steps(10)
        t_steady = time.time()
        cap.wait_steps(10)  # the daemon's own steady steps on both buses, to judge against
        t_down = time.time()
        vk.ip_link("down", vk.IFACE2)  # the node's copies on B are lost; candump -D stays
        m = db.get_message_by_name("QV_BusStatus")

        def b_page(up: int) -> Any:
            def pred(f: vk.Frame) -> bool:
                if f.msg.arbitration_id != BUS_STATUS_ID or f.msg.channel != vk.IFACE:
                    return False
                d = m.decode(bytes(f.msg.data), decode_choices=False)
                return bool(d["QV_BusPage"] == 1 and d["QV_B_Up"] == up)

            return pred

        cap.wait_for(b_page(0), 20, after=t_down, what="bus B reported down (QV_B_Up 0)")
        cap.wait_steps(DUAL_DOWN_STEPS)
        assert daemon.alive()
        vk.ip_link("up", vk.IFACE2)  # the node's next frame goes out on B again
        t_up = time.time()  # up by now: counted from the command's return, as above
        vote = db.get_message_by_name("AOA_Vote").frame_id
        first_b_out = cap.wait_for(
            lambda f: f.msg.arbitration_id == vote and f.msg.channel == vk.IFACE2,
            50,
            after=t_up,
            what="a vote sent on vcan1 after up",
        )
        first_b_in = cap.wait_for(
            lambda f: f.msg.arbitration_id in sensor_ids and f.msg.channel == vk.IFACE2,
            300,
            after=t_up,
            what="a sensor frame on vcan1 after up",
        )
        b_back = cap.wait_for(b_page(1), 50, after=first_b_in.t, what="bus B up again (QV_B_Up 1)")
        cap.wait_steps(10)
        t_end = time.time()
        rc = daemon.stop()
        frames = cap.frames()
    log = daemon.text()
    assert rc == 0, log
    a_frames = vk.on(frames, vk.IFACE)
    bs = vk.beats(db, a_frames)
    # the daemon kept its rate over the drill (else nothing below can be judged)
    skipped, _ = vk.judge(vk.between(bs, t_steady, t_end), "the dual-bus drill")
    # no missed step on A: one AOA_Vote per step from before the cut to the end, its
    # rolling counter never skipping; and no quality drop on any variable
    rows = [(t, d) for t, d in vk.decode(db, a_frames, "AOA_Vote") if t_steady <= t <= t_end]
    window = vk.between(bs, t_steady, t_end)
    assert len(rows) >= window[-1].steps - window[0].steps, (len(rows), window[0], window[-1])
    counters = [int(d["AOA_Counter"]) for _, d in rows]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters)), counters
    for var in config.variables:
        q = {d[f"{var.name}_Quality"] for t, d in vk.decode(db, a_frames, var.output.message)
             if t_steady <= t <= t_end}  # fmt: skip
        assert q == {4}, (var.name, q)
    # B lost and back: exactly one pair, for B, in the record and the daemon's counters
    events = read_events(tmp_path / "record.sqlite")
    pairs = [(e.kind, e.detail) for e in events if e.kind in ("bus_lost", "bus_restored")]
    assert [k for k, _ in pairs] == ["bus_lost", "bus_restored"], pairs
    assert all(d.startswith("B: ") for _, d in pairs), pairs
    assert "voting on A" in pairs[0][1], pairs
    health = [(t, d) for t, d in vk.decode(db, a_frames, "QV_Health")]
    assert [d["QV_Disconnects"] for t, d in health if t < t_down][-1] == 0
    assert {d["QV_Disconnects"] for t, d in health if t >= b_back.t} == {1}, health[-1]
    pages_b, pages_a = bus_pages(db, frames, "B"), bus_pages(db, frames, "A")
    assert {d["QV_B_Disconnects"] for t, d in pages_b if t >= b_back.t} == {1}
    assert {d["QV_A_Disconnects"] for _, d in pages_a} == {0}
    assert {d["QV_A_Up"] for t, d in pages_a if t >= t_steady} == {1}
    # an outage is not a bus error
    status = [d for t, d in vk.decode(db, a_frames, "QV_Status") if t >= t_up]
    assert status[-1]["QV_BusErrors"] == 0, status[-1]
    # B again within bus.resume_s of its link's return, in the daemon's slots (the grid's
    # origin from its heartbeats, as in the single-bus drill): its first vote sent on
    # vcan1 within ceil(resume_s / period) + 1 slots of the slot the link came up in;
    # and B's frames taken again (its page's frame count moving, QV_B_Up 1) within as
    # many slots of B's first sensor frame, plus one: the pages of A and B alternate
    origin = min(b.t - (b.slot + 1) * vk.PERIOD for b in bs)
    within = int(np.ceil(resume_s / vk.PERIOD)) + 1
    slot_up = int((t_up - origin) // vk.PERIOD)
    s_out = vk.beat_after(bs, first_b_out.t)
    assert s_out.slot - slot_up <= within, (s_out, slot_up, within, skipped)
    slot_in = int((first_b_in.t - origin) // vk.PERIOD)
    s_back = vk.beat_after(bs, b_back.t)
    assert s_back.slot - slot_in <= within + 1, (s_back, slot_in, within)
    frames_down = [d["QV_B_Frames"] for t, d in pages_b if t <= t_up][-1]
    back_page = next(d for t, d in pages_b if t >= b_back.t)
    assert back_page["QV_B_Frames"] != frames_down, (back_page, frames_down)
    # each frame counted once: of the two copies of a frame, one is the other's duplicate
    # (B's of A's mostly, A's of B's where the daemon took B's copy first: two buses keep
    # no order between them, measured 3 in 180), so at the stop B's frames are its own
    # duplicates plus A's; one more for each frame whose copy the daemon shed undecoded
    # (QV_FramesShed), and none else. B's copies before the cut were all counted too.
    shed = int(health[-1][1]["QV_FramesShed"])

    def bus_counts(name: str) -> list[tuple[int, int]]:
        return [
            (int(m[1]), int(m[2]))
            for e in events
            if e.kind == "bus_health" and e.detail.startswith(f"{name}: ")
            if (m := re.search(r"(\d+) frames \((\d+) duplicates", e.detail))
        ]

    counts_b, counts_a = bus_counts("B"), bus_counts("A")
    assert len(counts_b) >= 3 and counts_a, (counts_b, counts_a)  # loss, return, stop
    (frames_b, dup_b), (_, dup_a) = counts_b[-1], counts_a[-1]
    assert 0 <= frames_b - dup_b - dup_a <= shed, (counts_b, counts_a, shed)
    assert counts_b[0][1] > 0 and frames_b > counts_b[0][0], counts_b  # B carried copies
    # and the daemon's log says it once each, naming the bus
    assert log.count("B: interface lost") == 1, log
    assert log.count("B: reconnected") + log.count("B: frames again") == 1, log
