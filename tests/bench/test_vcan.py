"""The gateway on a real kernel vcan: the daemon as its own process, can-utils around it.

Run by ``tests/bench/run`` (natively where the kernel has vcan, else in a QEMU
guest). The daemon votes the 5 Hz copy of the bench config
(``tests/bench/config/bench5.yaml``): a guest without KVM cannot hold 100 Hz.
Sensors are candump logs written with the project's own codec and played by
``canplayer``; the bus is captured by ``candump -L`` and decoded with the DBC.

Every timing assertion is a count, an order or a rate over a run, in cycles of
the 5 Hz grid, never an absolute number of microseconds: the guest's CPU is an
emulated one on a shared host. Each bound says why it is what it is.
"""

from __future__ import annotations

import itertools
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
#: decodes them slowly): lanes not yet seen are invalid, and heal after healing_s (10 s)
COLD_START_S = 40.0


def wait_quality(cap: vk.Capture, db: Any, q: int, timeout: float, after: float = 0.0) -> float:
    vote = db.get_message_by_name("AOA_Vote")

    def ok(f: vk.Frame) -> bool:
        if f.msg.arbitration_id != vote.frame_id:
            return False
        return vote.decode(bytes(f.msg.data), decode_choices=False)["AOA_Quality"] == q

    return cap.wait_for(ok, timeout, after).t


# --------------------------------------------------------------------------- 1, 2, 8


@pytest.fixture(scope="module")
def paper_timer(cfg: tuple[Any, Any], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The paper scenario played into a timer-mode daemon; the capture and the times."""
    config, db = cfg
    tmp = tmp_path_factory.mktemp("paper_timer")
    steady, paper = tmp / "steady.log", tmp / "paper.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    vk.write_log(paper, paper_cycles(config), config, db, mark=0x7F1)
    with vk.bench(tmp) as procs:
        cap = procs[0]
        procs.append(vk.player(steady, tmp, loop=True, name="steady"))
        time.sleep(0.5)
        daemon = vk.Daemon(vk.config_vm(tmp), tmp)
        procs.append(daemon)
        wait_quality(cap, db, 4, COLD_START_S)
        time.sleep(PREROLL_S)
        # the scenario's player starts before the steady one stops: no gap in any lane
        # (a canplayer takes a while to start on an emulated CPU); the scenario's first
        # seconds carry the steady values, so the overlap only repeats them
        play = vk.player(paper, tmp, name="paper")
        procs.append(play)
        cap.wait_for(lambda f: f.msg.arbitration_id == 0x7F1, 60.0)
        procs[1].stop()
        play.proc.wait(PAPER_S * 3 + 60)
        time.sleep(0.5)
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


def test_paper_scenario_played_in(cfg: tuple[Any, Any], paper_timer: dict) -> None:
    config, db = cfg
    frames, t0 = paper_timer["frames"], paper_timer["t0"]
    rows = [(t - t0, d) for t, d in aoa(db, frames, since=t0) if t - t0 <= PAPER_S]
    # the output rate over the 40 s: one frame per cycle, within 1 %
    assert abs(len(rows) - PAPER_S * vk.RATE_HZ) <= 0.01 * PAPER_S * vk.RATE_HZ, len(rows)
    status = vk.decode(db, frames, "QV_Status")
    assert status and status[-1][1]["QV_Overruns"] == 0, status[-1]
    # the events the voter's own section 4 test checks, as the frames show them
    t_off, off = offline_paper(config)
    live = {
        "quality": vk.changes(rows, "AOA_Quality"),
        **{f"valid{i}": vk.changes(rows, f"AOA_Valid{i}") for i in (1, 2, 3, 4)},
        **{f"mis{i}": vk.changes(rows, f"AOA_Miscompare{i}") for i in (1, 2, 3, 4)},
    }
    for name, col in off.items():
        k = np.flatnonzero(np.diff(col.astype(int))) + 1
        expected = [(float(t_off[0]), float(col[0]))] + [
            (float(t_off[j]), float(col[j])) for j in k
        ]
        got = live[name]
        assert [v for _, v in got] == [v for _, v in expected], name
        # scenario row k is played at k/10 s and voted at the first step after it
        # arrives: 0..1 cycle later, plus the frames' way through the kernel
        for (tl, _), (te, _) in zip(got[1:], expected[1:], strict=True):
            assert -0.05 <= tl - te <= 2 * vk.PERIOD, (name, tl, te)
    # the paper's narrative, in its own terms
    q = [v for _, v in live["quality"]]
    assert q[0] == 4 and q[-1] == 0 and set(q) == {0, 2, 3, 4}
    assert live["mis2"][1][0] == pytest.approx(7.6, abs=PAPER_TOL)  # drift: persistent miscompare
    assert live["valid2"][2][0] == pytest.approx(21.5, abs=PAPER_TOL)  # back after 10 s healing
    assert live["mis3"][1][0] == pytest.approx(17.5, abs=PAPER_TOL)  # slow oscillation: miscompare
    assert 30.0 < live["mis1"][1][0] < 34.0  # frozen at zero: "a few seconds later"
    first_zero = next(t for t, v in live["quality"] if v == 0)
    assert first_zero == pytest.approx(36.0, abs=PAPER_TOL)  # saturated: both remaining fail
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
    live, offline = vk.replay(config, db, paper_timer["frames"])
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
    for name in names:  # per signal: two events one step apart may swap across signals
        a = [(k, v) for k, n, v in ev_live if n == name]
        b = [(k, v) for k, n, v in ev_off if n == name]
        assert [v for _, v in a] == [v for _, v in b], name
        assert all(abs(x[0] - y[0]) <= 1 for x, y in zip(a, b, strict=True)), (name, a, b)


def test_live_equals_replay_in_frame_mode_exactly(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    # Frame mode steps on the frame that completes a cycle's samples: the offline
    # pipeline, fed the captured input frames and stepped by the same rule, gives
    # every output frame, counters included (nothing depends on where a deadline
    # falls while the sensors send every cycle).
    config, db = cfg
    log = tmp_path / "paper.log"
    vk.write_log(log, paper_cycles(config, 25.0), config, db)
    with vk.bench(tmp_path) as procs:
        daemon = vk.Daemon(vk.config_vm(tmp_path, mode="frame"), tmp_path)
        procs.append(daemon)
        play = vk.player(log, tmp_path)
        procs.append(play)
        play.proc.wait(200)
        daemon.stop()  # before the sensors' silence reaches a timeout: no timing at the edge
        frames = procs[0].frames()
    live, offline = vk.replay(config, db, frames, mode="frame")
    assert len(live) >= 0.9 * 25 * vk.RATE_HZ
    assert live == offline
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


def test_a_sensor_unplugged_and_back(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    config, db = cfg
    others = vk.all_lanes(config) - {(0, 1)}
    rest, lane2 = tmp_path / "rest.log", tmp_path / "lane2.log"
    vk.write_log(rest, steady_cycle(config, others), config, db)
    vk.write_log(lane2, steady_cycle(config, {(0, 1)}), config, db, mark=0x7F2)
    sensor = db.get_message_by_name("AOA_2_Data").frame_id
    with vk.bench(tmp_path) as procs:
        cap = procs[0]
        procs.append(vk.player(rest, tmp_path, loop=True, name="rest"))
        p2 = vk.player(lane2, tmp_path, loop=True, name="lane2")
        procs.append(p2)
        time.sleep(0.5)
        procs.append(vk.Daemon(vk.config_vm(tmp_path), tmp_path))
        wait_quality(cap, db, 4, COLD_START_S)
        time.sleep(2.0)
        p2.stop()  # unplugged
        t_off = time.time()
        time.sleep(5.0)
        back = vk.player(lane2, tmp_path, loop=True, name="lane2b")
        procs.append(back)
        t_on = time.time()
        vote = db.get_message_by_name("AOA_Vote")
        cap.wait_for(
            lambda f: (
                f.msg.arbitration_id == vote.frame_id
                and vote.decode(bytes(f.msg.data), decode_choices=False)["AOA_Valid2"] == 1
            ),
            timeout=60.0,
            after=t_on,
        )
        time.sleep(1.0)
        frames = cap.frames()
    last = max(f.t for f in frames if f.msg.arbitration_id == sensor and f.t <= t_off)
    first = min(f.t for f in frames if f.msg.arbitration_id == sensor and f.t >= t_on)
    rows = aoa(db, frames, since=last)
    steps_to_lost = next(k for k, (_, d) in enumerate(rows) if d["AOA_Valid2"] == 0)
    # the voter counts from the first cycle the lane is invalid, which is the first
    # step more than timeout_s (3 cycles) after its last frame
    lost_cycles, back_cycles = healing_cycles(config, 50)
    timeout_cycles = round(config.variables[0].sensors[1].timeout_s * vk.RATE_HZ)
    # (on failure: what the daemon's status and health frames said meanwhile)
    window = [(round(t - last, 3), d) for t, d in vk.decode(db, frames, "QV_Status") if t >= last]
    health = [(round(t - last, 3), d) for t, d in vk.decode(db, frames, "QV_Health") if t >= last]
    seen = (steps_to_lost, [t for t, _ in rows[: steps_to_lost + 1]], window[:12], health[:12])
    assert timeout_cycles + lost_cycles <= steps_to_lost + 1 <= timeout_cycles + lost_cycles + 2, (
        seen
    )
    assert all(d["AOA_Quality"] == 3 for _, d in rows[steps_to_lost + 1 : steps_to_lost + 40])
    after = aoa(db, frames, since=first)
    steps_to_back = next(k for k, (_, d) in enumerate(after) if d["AOA_Valid2"] == 1)
    # healing_s (10 s) after the lane's frames return, as the voter alone counts
    # it, give or take the cycle the first frame lands in
    assert abs(steps_to_back - back_cycles) <= 1, (steps_to_back, back_cycles)
    assert back_cycles >= 10 * vk.RATE_HZ
    assert after[steps_to_back][1]["AOA_Quality"] == 4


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
    wait_quality(cap, db, 4, COLD_START_S)
    return daemon


def test_link_down_and_up_is_one_outage(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    config, db = cfg
    steady = tmp_path / "steady.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    cfg_path = vk.config_vm(tmp_path)
    with vk.bench(tmp_path) as procs:
        cap = procs[0]
        daemon = steady_daemon(procs, cap, db, steady, cfg_path, tmp_path)
        time.sleep(1.0)
        vk.ip_link("down")  # canplayer exits on ENETDOWN; candump -D stays
        time.sleep(3.0)
        down_status = [s for s in daemon.notify.poll() if "bus down" in s]
        assert daemon.alive()
        t_up = time.time()
        vk.ip_link("up")
        procs.append(vk.player(steady, tmp_path, loop=True, name="player2"))
        first = cap.wait_for(lambda f: f.msg.arbitration_id == 0x300, 10.0, after=t_up)
        time.sleep(2.0)
        rc = daemon.stop()
    log = daemon.text()
    assert rc == 0, log
    # the loop's STATUS= (every second) said so while the link was down
    assert down_status, daemon.notify.seen
    # resumed within bus.resume_s (0.5 s) of the link coming up: the link is looked
    # at every resume_s / 2 and the reopened bus sends at the next step (one period)
    assert first.t - t_up <= 0.5 + vk.PERIOD, first.t - t_up
    assert log.count("interface lost") == 1 and log.count("interface back") == 1, log
    kinds = [e.kind for e in read_events(tmp_path / "record.sqlite")]
    assert kinds.count("bus_lost") == 1 and kinds.count("bus_restored") == 1, kinds
    # honest after the outage: every lane timed out, so the quality is not 4 at once
    frames = cap.frames()
    rows = aoa(db, frames, since=t_up)
    assert rows[0][1]["AOA_Quality"] < 4
    # an outage is not a bus error: QV_BusErrors counts error frames, and there were none
    status = [d for t, d in vk.decode(db, frames, "QV_Status") if t >= t_up]
    assert status[-1]["QV_BusErrors"] == 0, status[-1]
    # it is one disconnect, on the health frame: none before the outage, one after it
    health = vk.decode(db, frames, "QV_Health")
    assert [d["QV_Disconnects"] for t, d in health if t < t_up - 3.0][-1] == 0
    after = [d["QV_Disconnects"] for t, d in health if t >= t_up]
    assert after and set(after) == {1}, after


# --------------------------------------------------------------------------- 5

#: steady seconds before the SIGHUP: the daemon's own cycle-to-cycle jitter
HUP_STEADY_S = 3.0

#: a flood lasts this long; RSS is sampled every half second
FLOOD_S = 6.0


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
        wait_quality(cap, db, 4, COLD_START_S)
        time.sleep(1.0)
        gen = vk.Proc(argv, log=tmp / "cangen.log")
        procs.append(gen)
        t_start = time.time()
        rss = []
        while time.time() - t_start < FLOOD_S:
            time.sleep(0.5)
            rss.append(daemon.rss_kib())
        gen.stop()
        t_end = time.time()
        time.sleep(2.0)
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
    rows = [(t, d) for t, d in vk.decode(db, run["frames"], "AOA_Vote") if t_start <= t <= t_end]
    # one output frame per 100 ms cycle over the flood, and the rolling counter
    # never skips: a missed cycle would show as both a gap and a jump
    assert len(rows) >= (t_end - t_start) * vk.RATE_HZ - 1, len(rows)
    counters = [int(d["AOA_Counter"]) for _, d in rows]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))
    gaps = np.diff([t for t, _ in rows])
    assert gaps.max() < 1.5 * vk.PERIOD, gaps.max()
    status = vk.decode(db, run["frames"], "QV_Status")
    assert status[-1][1]["QV_Overruns"] == 0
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
    # nothing reached the daemon to shed: the kernel's filter took the flood
    assert "more input than a cycle can decode" not in run["log"], run["log"]
    # and none shed on the health frame. Cycles with a backlog there may be (measured:
    # 14 in 6 s at host load 10): the kernel's filtering of the flood runs in the guest's
    # softirq on its one CPU, which delays the daemon's reads, but every frame it had
    # queued was still fresh, and so voted
    health = vk.decode(cfg[1], run["frames"], "QV_Health")
    assert health and health[-1][1]["QV_FramesShed"] == 0, health[-1]


def test_flood_of_a_watched_id(cfg: tuple[Any, Any], tmp_path: Path) -> None:
    # AOA lane 1's id with random payloads, as fast as vcan takes them: more than
    # the daemon can decode, so it must shed and keep its grid
    argv = [*vk.OTHER_NODE, "cangen", vk.IFACE, "-g", "0", "-I", "101", "-L", "4", "-D", "r"]
    run = flood(tmp_path, cfg, argv)
    assert_no_missed_cycle(cfg[1], run)
    # the excess, counted: one overload episode in the log and in the record, with its
    # counts of cycles with a backlog and frames shed
    assert run["log"].count("more input than a cycle can decode") == 1, run["log"]
    ends = [e.detail for e in read_events(run["record"]) if e.kind == "overload_end"]
    assert len(ends) == 1 and " 0 frames shed" not in ends[0], ends
    # and on the bus: the health frame's shed count since start is the episode's (the
    # only one: frames are shed only in an overload), saturated at the signal's maximum;
    # its backlog cycles since start include the episode's and those a slow daemon had
    # without shedding (measured: 38 since start, 16 in the episode)
    m = re.search(r"(\d+) cycles with a backlog, (\d+) frames shed", ends[0])
    assert m, ends[0]
    cycles, shed = int(m[1]), int(m[2])
    health = [d for t, d in vk.decode(cfg[1], run["frames"], "QV_Health")]
    assert health[-1]["QV_FramesShed"] == min(shed, 65535) > 0, (health[-1], ends[0])
    assert health[-1]["QV_BacklogCycles"] >= min(cycles, 255), (health[-1], ends[0])
    shed_seen = [int(d["QV_FramesShed"]) for d in health]
    assert shed_seen == sorted(shed_seen)  # a count since start never goes back


# --------------------------------------------------------------------------- 6


def test_sighup_takes_effect_without_a_gap_and_sigkill_keeps_the_record(
    cfg: tuple[Any, Any], tmp_path: Path
) -> None:
    config, db = cfg
    steady = tmp_path / "steady.log"
    vk.write_log(steady, steady_cycle(config), config, db)
    cfg_path = vk.config_vm(tmp_path)

    def lower_upper(name: str, params: dict) -> None:
        if name == "AOA":
            params["range"]["upper"] = 3.1  # lanes 1 and 2 (3.4, 3.2) now out of range

    with vk.bench(tmp_path) as procs:
        cap = procs[0]
        daemon = steady_daemon(procs, cap, db, steady, cfg_path, tmp_path)
        time.sleep(HUP_STEADY_S)  # the daemon's own steady jitter, to compare the reload with
        vk.config_vm(tmp_path, params_edit=lower_upper)  # the same file, rewritten
        t_hup = time.time()
        mark = len(daemon.notify.seen)
        daemon.proc.send_signal(signal.SIGHUP)
        daemon.notify.wait_for("RELOADING=1", 30.0, start=mark)
        daemon.notify.wait_for("READY=1", 120.0, start=mark)
        time.sleep(2.0)
        daemon.stop(signal.SIGKILL)
        t_kill = time.time()
        again = vk.Daemon(cfg_path, tmp_path, name="daemon2")
        procs.append(again)
        time.sleep(2.0)
        rc = again.stop()
        frames = cap.frames()
    assert rc == 0, again.text()
    rows = [(t, d) for t, d in aoa(db, frames, since=t_hup - 1.0) if t <= t_kill]
    range_at = next(t for t, d in rows if d["AOA_Range1"] == 1)
    assert range_at > t_hup
    assert all(d["AOA_Range3"] == 0 and d["AOA_Range4"] == 0 for _, d in rows)
    # no gap: the new config is parsed in a helper thread and swapped in between two
    # steps, so the frames keep their counter (a new pipeline once restarted it at 0)...
    counters = [int(d["AOA_Counter"]) for _, d in rows]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters)), counters
    # ... and their period. What "no gap" can mean is measured on the same daemon in
    # the same run: its steady seconds before the SIGHUP. The parse takes half of the
    # CPU for seconds (in the guest: 5-15 s of an emulated CPU), so a daemon whose
    # steady steps already come late (gaps past 1.25 periods: it runs near its CPU's
    # limit) may lose one slot to it, counted in its own QV_SkippedDeadlines; a daemon
    # with CPU to spare loses none. A parse in the loop thread, or a garbage collection
    # during it (0.65 s measured), costs several slots and fails either way.
    steady = [t for t, _ in aoa(db, frames, since=t_hup - HUP_STEADY_S) if t < t_hup]
    jitter = float(np.diff(steady).max())
    spare = 0 if jitter <= 1.25 * vk.PERIOD else 1
    health = [(t, d) for t, d in vk.decode(db, frames, "QV_Health") if t <= t_kill]
    skipped = [int(d["QV_SkippedDeadlines"]) for t, d in health if t >= t_hup - vk.PERIOD]
    lost = skipped[-1] - skipped[0]
    assert lost <= spare, (lost, spare, jitter)
    gaps = np.diff([t for t, _ in rows if t >= t_hup - vk.PERIOD])
    assert gaps.max() < (1.5 + spare) * vk.PERIOD + max(0.0, jitter - vk.PERIOD), (
        gaps.max(),
        jitter,
    )
    # after SIGKILL and a restart the SQLite record is intact and has both runs
    record = tmp_path / "record.sqlite"
    with sqlite3.connect(record) as db_conn:
        assert db_conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    kinds = [(e.kind, e.variable, e.signal, e.state) for e in read_events(record)]
    assert ("reload", None, None, None) in [(k, None, None, None) for k, *_ in kinds]
    assert ("range", "AOA", 1, "declared") in kinds
    assert [k for k, *_ in kinds].count("start") == 2
    assert kinds[-1][0] == "stop"  # the second run stopped cleanly; the first never could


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
        vk.player(bad_log, tmp_path, name="bad").proc.wait(60)
        time.sleep(2.0)
        rc = daemon.stop()
        frames = cap.frames()
    assert rc == 0, daemon.text()
    assert sum(f.msg.arbitration_id == 0x101 and f.msg.is_remote_frame for f in frames) == 5
    rows = aoa(db, frames, since=t_bad)
    # outputs keep coming, unchanged: none of these frames is a sample of lane 1
    assert len(rows) >= 3.0 * vk.RATE_HZ
    assert all(d["AOA_Quality"] == 4 and d["AOA_Voted"] == pytest.approx(3.1) for _, d in rows)
    status = [d for t, d in vk.decode(db, frames, "QV_Status") if t >= t_bad]
    # five of each: wrong length and remote are rejected, error frames are bus errors
    assert status[-1]["QV_FramesRejected"] == 10, status[-1]
    assert status[-1]["QV_BusErrors"] == 5, status[-1]
    assert any(d["QV_BusOff"] == 1 for d in status), "a bus-off report never reached a status frame"
    # and counted, on the health frame: five bus-off reports
    health = [d for t, d in vk.decode(db, frames, "QV_Health") if t >= t_bad]
    assert health[-1]["QV_BusOffCount"] == 5, health[-1]
