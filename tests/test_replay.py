"""``quadvote replay``: the paper scenario simulated then replayed shows section 4's events;
outputs byte-identical run to run; the messy-log policies; the record; the figures."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
from kit import BENCH_YAML, ROOT

from gateway.cli import main
from gateway.files.csvio import OUTPUT_COLUMNS, REPLAY_INPUT_COLUMNS
from gateway.files.logs import read_logs

SCENARIOS = ROOT / "config" / "scenarios"
TOL = 0.3  # seconds, as tests/test_paper_section4.py


@pytest.fixture(scope="module")
def paper_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "paper.blf"
    assert (
        main(["simulate", str(SCENARIOS / "paper.yaml"), "-c", str(BENCH_YAML), "-o", str(out)])
        == 0
    )
    return out


def run_replay(log, outdir, *extra):
    return main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(outdir), *extra])


def cycles(path):
    lines = path.read_text().splitlines()
    head = lines[0].split(",")
    rows = np.array([[float(c) for c in line.split(",")] for line in lines[1:]])
    return {name: rows[:, j] for j, name in enumerate(head)}


def lanes(d, name):
    return np.stack([d[f"{name}{i}"] for i in range(1, 5)], axis=1).astype(bool)


def first(d, mask, after=0.0):
    idx = np.flatnonzero(mask & (d["t"] >= after))
    assert idx.size, f"never after {after}"
    return float(d["t"][idx[0]])


@pytest.fixture(scope="module", params=["timer", "frame"])
def paper_replay(request, paper_log, tmp_path_factory):
    outdir = tmp_path_factory.mktemp(f"replay-{request.param}")
    assert run_replay(paper_log, outdir, "--mode", request.param) == 0
    return outdir, cycles(outdir / "paper.AOA.csv")


def test_paper_scenario_replayed_shows_section_4s_events(paper_replay):
    """The same events tests/test_paper_section4.py checks on the voter alone, here through
    the DBC's encoding, the log, the decode and the stepping core."""
    _, d = paper_replay
    inst, mis, valid = lanes(d, "inst"), lanes(d, "miscompare"), lanes(d, "valid")
    q, voted = d["quality"], d["voted"]
    assert len(d["t"]) == 4000
    assert voted[0] == pytest.approx(3.1, abs=0.01) and q[0] == 4
    # 4.5 s: the spike, instantaneous only
    assert first(d, inst[:, 1]) == pytest.approx(4.5, abs=TOL)
    assert not mis[: int(5.0 * 100), 1].any()
    # the drift: instantaneous at about 6.7 s, persistent at 7.6 s, cleared 11.5 s, valid 21.5 s
    assert first(d, inst[:, 1], after=5.0) == pytest.approx(6.7, abs=TOL)
    t_mis = first(d, mis[:, 1])
    assert t_mis == pytest.approx(7.6, abs=TOL)
    assert first(d, ~mis[:, 1], after=t_mis) == pytest.approx(11.5, abs=TOL)
    assert first(d, valid[:, 1], after=t_mis) == pytest.approx(21.5, abs=TOL)
    # the out-of-band oscillation of signal 3: persistent miscompare at 17.5 s, quality 2
    assert not lanes(d, "osc_possible").any() and not lanes(d, "osc").any()
    t3 = first(d, mis[:, 2])
    assert t3 == pytest.approx(17.5, abs=TOL)
    k3 = int(np.searchsorted(d["t"], t3))
    assert q[k3] == 2 and voted[k3] == pytest.approx(3.15, abs=0.01)
    # signal 1 freezes at 30 s, then signal 2 saturates at 35 s: both fail at about 36 s
    assert first(d, inst[:, 0], after=29.0) == pytest.approx(30.0, abs=TOL)
    assert 30.0 < first(d, mis[:, 0]) < 34.0
    k35 = int(np.searchsorted(d["t"], 35.05))
    assert voted[k35] == pytest.approx(6.45, abs=0.01) and q[k35] == 2
    t_fail = first(d, q == 0, after=35.0)
    assert t_fail == pytest.approx(36.0, abs=TOL)
    assert (q[int(np.searchsorted(d["t"], t_fail)) :] == 0).all()
    assert not lanes(d, "range").any() and not lanes(d, "flagged").any()


def test_outputs_are_written_and_read_back(paper_replay, paper_log):
    outdir, _ = paper_replay
    head = (outdir / "paper.AOA.csv").read_text().splitlines()[0]
    assert head == ",".join((*OUTPUT_COLUMNS, *REPLAY_INPUT_COLUMNS))
    for name in ("PITCH_RATE", "AIRSPEED"):  # configured, never in the log: quality 0
        assert (cycles(outdir / f"paper.{name}.csv")["quality"] == 0).all()
    out_frames = list(read_logs([outdir / "paper.blf"]))
    n_in = len(list(read_logs([paper_log])))
    summary = json.loads((outdir / "paper.summary.json").read_text())
    assert summary["cycles"] == 4000 and summary["frames_in"] == n_in == 16000
    # per step: 3 voted frames, the status frame and the health frame
    assert len(out_frames) == n_in + summary["frames_out"] == n_in + 5 * 4000
    times = [t for _, t in out_frames]
    assert times == sorted(times)
    assert any(not m.is_rx for m, _ in out_frames)
    assert summary["never_seen"][:1] == ["PITCH_RATE lane 1 (PITCH_RATE_1_Data)"]
    # a variable none of whose sensors appear: one line, not four lanes
    assert summary["silent_variables"] == ["PITCH_RATE", "AIRSPEED"]
    assert (
        "variables whose sensors never appear in the log: PITCH_RATE, AIRSPEED"
        in (summary["warnings"])
    )
    assert not any("sensors never seen" in w for w in summary["warnings"])
    events = [json.loads(x) for x in (outdir / "paper.events.jsonl").read_text().splitlines()]
    assert set(events[0]) == {"t", "log_time", "variable", "signal", "kind", "state"}
    mis2 = [e for e in events if e["variable"] == "AOA" and e["kind"] == "miscompare"
            and e["signal"] == 2]  # fmt: skip
    assert mis2[0]["state"] == "declared" and mis2[0]["t"] == pytest.approx(7.6, abs=TOL)


def test_two_replays_are_byte_identical(paper_log, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_replay(paper_log, a, "--mode", "frame") == 0
    assert run_replay(paper_log, b, "--mode", "frame") == 0
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    assert len(names) == 6
    for name in names:
        if name.endswith(".summary.json"):
            ja, jb = (json.loads((d / name).read_text()) for d in (a, b))
            ja.pop("outputs"), jb.pop("outputs")
            assert ja == jb
        else:
            assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.parametrize("fmt", ["asc", "log"])
def test_output_format_follows_the_input_or_format(paper_log, tmp_path, fmt):
    outdir = tmp_path / "o"
    assert run_replay(paper_log, outdir, "--format", fmt, "--stop", "2") == 0
    frames = list(read_logs([outdir / f"paper.{fmt}"]))
    assert len(frames) == 800 + 5 * 200  # the log, then per step 3 voted, status and health


def test_start_stop_and_the_record(paper_log, tmp_path, capsys):
    db = tmp_path / "rec.db"
    outdir = tmp_path / "o"
    assert run_replay(paper_log, outdir, "--start", "5", "--stop", "10", "--record", str(db)) == 0
    d = cycles(outdir / "paper.AOA.csv")
    assert len(d["t"]) == 500
    out = capsys.readouterr()
    assert "500 cycles" in out.out and "warning: variables whose sensors never appear" in out.err
    assert f"written: {outdir / 'paper.blf'}" in out.out  # stdout lists the files written
    rows = sqlite3.connect(db).execute("SELECT wall, kind, state, detail FROM events").fetchall()
    assert rows[0][1] == "replay" and "paper.blf" in rows[0][3]
    faults = [r for r in rows if r[1] == "miscompare"]
    assert faults and all(r[3] == "paper.blf" for r in faults)
    assert faults[0][0].startswith("2023-11-14T22:13:2")  # the log's time, not today's


def test_messy_real_log_replays_and_says_what_it_saw(tmp_path, capsys):
    """python-can's multi-channel ASC (FD, remote, error frames, extended ids): nothing of it
    is ours, so every sensor times out, and the summary names the foreign ids."""
    log = ROOT / "tests" / "fixtures" / "logs" / "python-can_logfile.asc"
    outdir = tmp_path / "o"
    assert run_replay(log, outdir, "--format", "blf") == 0
    summary = json.loads((outdir / "python-can_logfile.summary.json").read_text())
    assert summary["pipeline"]["error_frames"] == 4 and summary["pipeline"]["remote"] == 4
    assert summary["unknown_ids"] and summary["logs"][0]["channels"]["2"] == 7
    assert len(summary["never_seen"]) == 12
    assert (cycles(outdir / "python-can_logfile.AOA.csv")["quality"] == 0).all()
    assert "ids the config does not use" in capsys.readouterr().out


def test_empty_log_is_an_error(tmp_path, capsys):
    (tmp_path / "e.log").write_text("")
    assert run_replay(tmp_path / "e.log", tmp_path / "o") == 2
    assert "e.log: the log holds no frames" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_corrupt_log_leaves_no_half_written_output(tmp_path, capsys):
    log = tmp_path / "bad.log"
    lines = [f"({1.7e9 + k * 0.01:.6f}) can0 100#01\n" for k in range(100)]
    lines[60] = "(1700000000.600000) can0 1Z0#01\n"
    log.write_text("".join(lines))
    outdir = tmp_path / "o"
    assert run_replay(log, outdir) == 2
    assert "bad.log:61: cannot read this candump log" in capsys.readouterr().err
    assert list(outdir.iterdir()) == []


def test_plot_draws_one_figure_per_variable_seen(paper_log, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    outdir = tmp_path / "o"
    assert run_replay(paper_log, outdir, "--plot", "--stop", "40") == 0
    # PITCH_RATE and AIRSPEED never appear in the log: one summary line, no blank figures
    assert sorted(p.name for p in outdir.glob("*.png")) == ["paper.AOA.png"]
    assert (outdir / "paper.AOA.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr()
    assert str(outdir / "paper.AOA.png") in out.out
    assert out.err.count("PITCH_RATE") == 1


def test_plot_without_matplotlib_is_a_note(paper_log, tmp_path, capsys, monkeypatch):
    import gateway.tools.plot

    monkeypatch.setattr(gateway.tools.plot, "available", lambda: False)
    outdir = tmp_path / "o"
    assert run_replay(paper_log, outdir, "--plot", "--stop", "1") == 0
    err = capsys.readouterr().err
    assert "note: --plot needs matplotlib" in err and err.count("note:") == 1
    assert (outdir / "paper.AOA.csv").exists() and not list(outdir.glob("*.png"))


def test_backwards_timestamps_are_counted_in_the_summary(tmp_path, paper_log):
    frames = list(read_logs([paper_log]))[:400]
    log = tmp_path / "jitter.log"  # written by hand: python-can's writer clamps such times
    with open(log, "w") as f:
        for k, (msg, t) in enumerate(frames):
            t -= 0.00004 if k == 101 else 0.0
            f.write(f"({t:.6f}) can0 {msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}\n")
    outdir = tmp_path / "o"
    assert run_replay(log, outdir) == 0
    summary = json.loads((outdir / "jitter.summary.json").read_text())
    assert summary["logs"][0]["backwards"] == 1
    assert any("1 frames stamped earlier" in w for w in summary["warnings"])


def _candump(path, frames):
    with open(path, "w") as f:
        for msg, t in frames:
            f.write(f"({t:.6f}) can0 {msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}\n")


def test_a_pause_below_max_gap_keeps_the_grid_running_and_the_sensors_time_out(paper_log, tmp_path):
    frames = list(read_logs([paper_log]))
    t0 = frames[0][1]
    kept = [(m, t) for m, t in frames if not 5.0 <= t - t0 < 7.0 and t - t0 < 10.0]
    _candump(tmp_path / "gap.log", kept)
    outdir = tmp_path / "o"
    assert run_replay(tmp_path / "gap.log", outdir, "--max-gap", "inf") == 0
    d = cycles(outdir / "gap.AOA.csv")
    assert len(d["t"]) == 1000  # one step per slot, through the gap too
    in_gap = (d["t"] > 5.05) & (d["t"] < 6.95)
    assert (d["quality"][in_gap] == 0).all() and (d["quality"][d["t"] < 4.4] == 4).all()
    summary = json.loads((outdir / "gap.summary.json").read_text())
    assert summary["logs"][0]["longest_gap_s"] == pytest.approx(2.0, abs=0.02)
    assert summary["pipeline"]["timeouts"] >= 4 * 190


def test_several_logs_replay_as_one(paper_log, tmp_path):
    frames = list(read_logs([paper_log]))[: 4 * 1000]
    _candump(tmp_path / "whole.log", frames)
    _candump(tmp_path / "part2.log", frames[2000:])  # given first: the order does not matter
    _candump(tmp_path / "part1.log", frames[:2000])
    one, two = tmp_path / "one", tmp_path / "two"
    assert run_replay(tmp_path / "whole.log", one) == 0
    args = ["replay", str(tmp_path / "part2.log"), str(tmp_path / "part1.log"), "-c",
            str(BENCH_YAML), "-o", str(two)]  # fmt: skip
    assert main(args) == 0
    assert (one / "whole.AOA.csv").read_bytes() == (two / "part2.AOA.csv").read_bytes()
