"""quadvote sweep: the daemon's inputs, the scoring definitions, blocks, outputs and bad input."""

from __future__ import annotations

import csv
import json
import math
import sys

import numpy as np
import pytest
from kit import BENCH_YAML
from kit.sims import BIAS_DROPOUT, simulate, write_grid

from gateway.cli import main
from gateway.core.stepper import Stepper
from gateway.daemon.builder import load
from gateway.files.logs import read_logs
from gateway.tools.sweep import engine, parse_grid
from gateway.tools.sweep.capture import Inputs, capture
from gateway.tools.sweep.engine import SweepSpec, Unit, run_unit
from gateway.tools.sweep.grid import apply
from gateway.tools.sweep.score import (
    DECLARED,
    DETECTED_BY,
    INDICATIONS,
    SIGNAL_KINDS,
    Scoring,
    chunk_for,
    step_lanes,
)
from gateway.tools.sweep.truth import Fault, Truth, find_truth, load_truth
from gateway.voter import VoterBank

SPLIT = """
duration_s: 9
variables:
  AOA:
    truth: {kind: sine, mean: 3.0, amplitude: 0.3, frequency_hz: 0.2}
    faults: [{kind: split, start_s: 5, end_s: 9, separation: 3.0}]
    sensors:
      - faults: [{kind: spike, start_s: 1.0, end_s: 1.05, value: 4.0}]
      - {offset: 0.05}
      - faults: [{kind: noise, sigma: 0.05}]
      - {offset: -0.05}
"""

GRID = {
    "variable": "AOA",
    "product": {
        "miscompare.persistent_on": [1.2, 1.5, 3.0],
        "miscompare.filter_tau_s": [0.5, 1.0],
    },
    "sets": [
        {"name": "tight", "miscompare.persistent_on": 0.08, "miscompare.persistent_off": 0.05}
    ],
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep-logs")
    return {
        "bias": simulate(d, "bias", BIAS_DROPOUT),
        "split": simulate(d, "split", SPLIT),
        "plain": simulate(d, "plain", BIAS_DROPOUT, fmt="log", truth=False),
    }


@pytest.fixture(scope="module")
def gw():
    return load(BENCH_YAML)


def _aoa(gw):
    return gw.config.variable("AOA").params


# ----------------------------------------------------------------- the daemon's own inputs


def test_the_captured_inputs_are_the_daemons_and_a_lane_votes_as_the_daemon(gw, logs):
    """The pipeline stepped as the daemon and replay step it, and the sweep's capture of
    the same log: a lane with the config's parameters votes what the daemon voted, and
    its declarations are the daemon's fault events."""
    log = logs["bias"]
    daemon = load(BENCH_YAML)
    frames = list(read_logs([log]))
    period = daemon.settings.period_s
    stepper = Stepper(daemon.pipeline, daemon.settings, frames[0][1] - period / 2)
    steps = list(stepper.run(frames)) + list(stepper.advance_to(stepper.deadline))
    v = daemon.pipeline.names.index("AOA")

    inputs = capture(gw, log, "AOA")
    assert inputs.steps == len(steps)
    assert inputs.slot.tolist() == [s.slot for s in steps]
    bank = VoterBank(_aoa(gw))
    for k, s in enumerate(steps):
        out = bank.step(inputs.values[k : k + 1], inputs.valid[k : k + 1], inputs.reset[k : k + 1])
        want = s.result.output
        assert out.voted[0] == want.voted[v] and out.quality[0] == want.quality[v]
        assert (out.valid[0] == want.valid[v]).all()

    truth = load_truth(*find_truth(log), "AOA", 100.0)
    m = step_lanes(inputs, [_aoa(gw), _aoa(gw)], truth)
    quality = np.array([s.result.output.quality[v] for s in steps])
    assert m.quality_steps[:, 0].tolist() == [int((quality == q).sum()) for q in range(5)]
    events = [e for s in steps for e in s.result.events if e.variable == "AOA"]
    roles = dict(zip(DECLARED, ("miscompare", "range", "flagged", "osc", "split_confirmed"),
                     strict=True))  # fmt: skip
    for d, kind in enumerate(DECLARED):
        n = sum(1 for e in events if e.kind == roles[kind] and e.state == "declared")
        assert m.declared[d, 0] == n, kind
    assert m.declared[0, 0] == 1 and m.declared[2, 0] == 1  # the bias, the dropout
    voted = np.array([s.result.output.voted[v] for s in steps])
    assert m.max_error[0] == np.abs(voted - 3.0).max()
    # detections: the bias by the miscompare, at the daemon's miscompare event
    first = {f.kind: f for f in m.faults}
    declared_at = next(e.t for e in events if e.kind == "miscompare" and e.signal == 2)
    k = next(i for i, s in enumerate(steps) if s.t == declared_at)
    assert m.delay_cycles[m.faults.index(first["bias"]), 0] == steps[k].slot - 200
    assert INDICATIONS[m.detect_kind[m.faults.index(first["dropout"]), 0]] == "flagged"


def test_a_lane_with_the_configs_parameters_votes_what_replay_writes(gw, logs, tmp_path):
    """The same log through ``quadvote replay`` (its own grid origin and stepping): its
    AOA CSV is what the sweep's lane with the config's parameters votes, cycle for cycle."""
    from gateway.tools.replay import replay

    log = logs["split"]
    replay(load(BENCH_YAML), read_logs([log]), tmp_path, log_names=[log], progress=False)
    rows = _read(tmp_path / "split.AOA.csv")
    inputs = capture(gw, log, "AOA")
    assert len(rows) == inputs.steps
    outs = VoterBank(_aoa(gw)).run(inputs.values, inputs.valid, inputs.reset)
    for row, out in zip(rows, outs, strict=True):
        assert row["voted"] == repr(float(out.voted[0])) and int(row["quality"]) == out.quality[0]
        assert row["faded"] == repr(float(out.faded[0]))


# ----------------------------------------------------------------- the scoring, defined


def _synthetic(n=1000):
    """Sensors around 3.0; sensor 2 off by 2.5 in cycles 200..400, sensor 3 in 600..800."""
    x = np.tile([3.1, 3.0, 2.9, 3.05], (n, 1))
    x[200:400, 1] += 2.5
    x[600:800, 2] -= 2.5
    start, phase = 1000.0, 0.001
    inputs = Inputs(
        slot=np.arange(n),
        values=x,
        valid=np.ones((n, 4), dtype=bool),
        reset=np.zeros(n, dtype=bool),
        origin=start + phase - 0.005,
        period=0.01,
        first_t=start + phase,
    )
    return inputs, start, phase


def _truth(faults, n=1000, start=1000.0, phase=0.001):
    return Truth("t.csv", "f.json", 100.0, start, phase, n, np.full(n, 3.0), tuple(faults))


def _first(bank_outs, attr, signal):
    return next(k for k, o in enumerate(bank_outs) if getattr(o, attr)[0, signal])


def test_detection_delay_false_alarm_and_window(gw):
    inputs, *_ = _synthetic()
    base = _aoa(gw)
    outs = VoterBank(base).run(inputs.values, inputs.valid, inputs.reset)
    at2 = _first(outs, "miscompare", 1)
    at3 = _first(outs, "miscompare", 2)
    bias = Fault(0, 2, "bias", 200, 400, 100.0)
    m = step_lanes(inputs, [base, base], _truth([bias]))
    assert m.faults == (bias,)
    assert m.delay_cycles[0].tolist() == [at2 - 200] * 2
    assert INDICATIONS[m.detect_kind[0, 0]] == "miscompare"
    assert m.declared[SIGNAL_KINDS.index("miscompare")].tolist() == [2, 2]
    assert m.false_alarms.tolist() == [1, 1]  # signal 3's: no fault of the truth explains it
    # the window: a fault said to last one cycle, detected later only within the window
    short = Fault(0, 2, "bias", 200, 201, 100.0)
    late = (at2 - 201) * 0.01
    m = step_lanes(inputs, [base], _truth([short]), Scoring(window_s=late + 0.01))
    assert m.delay_cycles[0, 0] == at2 - 200 and m.false_alarms[0] == 1
    m = step_lanes(inputs, [base], _truth([short]), Scoring(window_s=late - 0.01))
    assert m.delay_cycles[0, 0] == -1 and m.false_alarms[0] == 2  # missed, and unexplained
    # a fault of the whole variable explains every signal's declarations
    split = Fault(1, None, "split", 550, 900, 100.0)
    m = step_lanes(inputs, [base], _truth([bias, split]))
    assert m.false_alarms[0] == 0 and m.delay_cycles[1, 0] == -1  # no split declared
    assert at3 > 600


def test_disturbances_are_neither_faults_nor_explanations(gw):
    inputs, *_ = _synthetic()
    base = _aoa(gw)
    noise = Fault(0, 3, "noise", 0, 1000, 100.0)
    bias = Fault(1, 2, "bias", 200, 400, 100.0)
    m = step_lanes(inputs, [base], _truth([noise, bias]))
    assert m.faults == (bias,) and m.false_alarms[0] == 1  # signal 3's, under the noise
    m = step_lanes(inputs, [base], _truth([noise, bias]), Scoring(disturbances=()))
    assert m.faults == (noise, bias) and m.false_alarms[0] == 0
    assert m.delay_cycles[0, 0] >= 600 - 0  # the noise "detected" by signal 3's miscompare


def _reference(inputs, params, truth, scoring):
    """The definitions of docs/sweep.md, step by step and lane by lane, the slow way."""
    p = len(params)
    bank = VoterBank(list(params))
    n = inputs.steps
    outs = [
        bank.step(np.repeat(inputs.values[k][None], p, 0), np.repeat(inputs.valid[k][None], p, 0),
                  np.repeat(inputs.reset[k], p))
        for k in range(n)
    ]  # fmt: skip
    cycles = truth.cycles_of(inputs.slot, inputs.first_t, inputs.period)
    window = round(scoring.window_s / inputs.period)
    faults = [f for f in truth.faults if f.kind not in scoring.disturbances]

    def inside(f, c):
        return f.first_cycle <= c < f.end_cycle + window

    quality = np.array([o.quality for o in outs])
    voted = np.array([o.voted for o in outs])
    ind = {
        "miscompare": np.array([o.miscompare for o in outs]),
        "range": np.array([o.range for o in outs]),
        "flagged": np.array([o.flagged for o in outs]),
        "osc": np.array([o.osc for o in outs]),
        "inst": np.array([o.inst for o in outs]),
    }
    split = np.array([o.split_confirmed for o in outs])
    ref = {"quality": [[int((quality[:, j] == q).sum()) for j in range(p)] for q in range(5)]}
    ref["max_dev"] = np.abs(voted - voted[:, -1:]).max(axis=0).tolist()
    ref["max_err"] = np.abs(voted - truth.truth[cycles][:, None]).max(axis=0).tolist()
    declared = np.zeros((len(DECLARED), p), dtype=int)
    false = np.zeros(p, dtype=int)
    for j in range(p):
        for d, kind in enumerate(DECLARED):
            for s in [None] if kind == "split" else range(4):
                a = split[:, j] if s is None else ind[kind][:, j, s]
                for k in range(n):
                    if a[k] and (k == 0 or not a[k - 1]):
                        declared[d, j] += 1
                        c = cycles[k]
                        ok = any(
                            inside(f, c) and (s is None or f.signal in (None, s + 1))
                            for f in faults
                        )
                        false[j] += not ok
    ref["declared"] = declared.tolist()
    ref["false"] = false.tolist()
    delay = np.full((len(faults), p), -1)
    for fi, f in enumerate(faults):
        for j in range(p):
            for k in range(n):
                if not inside(f, cycles[k]):
                    continue
                hit = False
                for kind in DETECTED_BY[f.kind]:
                    if kind == "split":
                        hit |= bool(split[k, j])
                    elif f.signal is None:
                        hit |= bool(ind[kind][k, j].any())
                    else:
                        hit |= bool(ind[kind][k, j, f.signal - 1])
                if hit:
                    delay[fi, j] = cycles[k] - f.first_cycle
                    break
    ref["delay"] = delay.tolist()
    return ref


def test_the_chunked_measurements_equal_the_definitions_step_by_step(gw, logs):
    """Nine lanes (not a whole word of eight), a log longer than a chunk and not a whole
    number of them, faults of every family: the fast path equals the slow definitions."""
    base = _aoa(gw)
    grid = parse_grid(
        {"product": {"miscompare.persistent_on": [0.4, 1.5, 3.0],
                     "miscompare.persistent_off": [0.3],
                     "split.persistence_s": [0.1, 0.5, 2.0]}},
        "<grid>",
    )  # fmt: skip
    params = [grid.params(base, i) for i in range(9)] + [base]
    for name in ("bias", "split"):
        inputs = capture(gw, logs[name], "AOA")
        chunk = chunk_for(len(params))
        assert inputs.steps % chunk and inputs.steps > 2 * chunk
        truth = load_truth(*find_truth(logs[name]), "AOA", 100.0)
        scoring = Scoring(window_s=0.5, disturbances=())
        m = step_lanes(inputs, params, truth, scoring)
        ref = _reference(inputs, params, truth, scoring)
        assert m.quality_steps.tolist() == ref["quality"]
        assert m.max_deviation.tolist() == ref["max_dev"]
        assert m.max_error.tolist() == ref["max_err"]
        assert m.declared.tolist() == ref["declared"]
        assert m.false_alarms.tolist() == ref["false"]
        assert m.delay_cycles.tolist() == ref["delay"]
        assert (m.declared.sum() > 0) and (m.delay_cycles >= 0).any()


def test_a_set_scores_the_same_in_any_block(gw, logs):
    g = parse_grid(GRID, "<grid>")
    spec = SweepSpec(str(BENCH_YAML.resolve()), "AOA", g, extra_baseline=True)
    path = str(logs["split"])
    n = spec.n_sets
    whole = run_unit(spec, Unit(0, path, 0, 0, n)).metrics
    parts = [run_unit(spec, Unit(0, path, b, s, min(n, s + 3))).metrics for b, s in
             enumerate(range(0, n, 3))]  # fmt: skip
    for name in ("quality_steps", "declared", "delay_cycles", "detect_kind"):
        joined = np.concatenate([getattr(p, name) for p in parts], axis=1)
        assert np.array_equal(getattr(whole, name), joined), name
    for name in ("max_deviation", "max_error", "false_alarms"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        assert getattr(whole, name).tobytes() == joined.tobytes(), name


# ----------------------------------------------------------------- the command


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_sweep_command_ranks_the_sets_and_writes_every_figure(tmp_path, logs, capsys):
    grid = write_grid(tmp_path, GRID)
    out = tmp_path / "out"
    rc = main(["sweep", str(logs["bias"]), str(logs["split"]), "-c", str(BENCH_YAML),
               "--grid", str(grid), "-o", str(out), "--top", "3"])  # fmt: skip
    assert rc == 0
    stdout = capsys.readouterr().out
    sets = _read(out / "sweep.csv")
    assert len(sets) == 8  # 1 listed + 6 product + the config's own set (not in the grid)
    assert sets[0]["name"] == "tight" and sets[-1]["name"] == "config"
    assert sets[-1]["baseline"] == "1" and sets[-1]["miscompare.filter_tau_s"] == "2.0"
    ranked = sorted(sets, key=lambda r: int(r["rank"]))
    scores = [float(r["score"]) for r in ranked]
    assert scores == sorted(scores)
    for r in sets:
        assert r["logs"] == "2" and r["logs_truth"] == "2" and r["faults"] == "4"
        assert int(r["detected"]) + int(r["missed"]) == 4
    # the score is the documented sum of the weighted figures, summed over the logs
    rows = _read(out / "sweep.logs.csv")
    assert len(rows) == 16
    for r in rows:
        want = (
            10 * int(r["missed"])
            + 5 * int(r["false_alarms"])
            + float(r["total_delay_s"])
            + float(r["max_error"])
            + 0.01 * float(r["below4_s"])
        )
        assert math.isclose(float(r["score"]), want, rel_tol=1e-12)
    for s in sets:
        mine = [r for r in rows if r["set"] == s["set"]]
        assert float(s["score"]) == sum(float(r["score"]) for r in mine)
    # the tightest set (ON 0.08) declares healthy signals: false alarms, ranked last
    assert int(sets[0]["false_alarms"]) > 0 and ranked[-1]["name"] == "tight"
    # a set whose ON threshold the bias never reaches misses it
    high = [r for r in rows if r["log"].endswith("bias.blf") and
            float(sets[int(r["set"])]["miscompare.persistent_on"]) == 3.0]  # fmt: skip
    assert high and all(r["missed"] == "1" for r in high)
    det = _read(out / "sweep.detections.csv")
    assert len(det) == 8 * 4
    spike = [d for d in det if d["kind"] == "spike"]
    assert spike and all(d["by"] == "inst" and d["delay_s"] == "0.0" for d in spike)
    assert {d["by"] for d in det if d["kind"] == "split" and d["detected"] == "1"} == {"split"}
    tight_split = [d for d in det if d["kind"] == "split" and d["set"] == "0"]
    assert tight_split[0]["detected"] == "0"  # its false alarms left fewer than four valid
    assert "noise" not in {d["kind"] for d in det}  # a disturbance by default
    # the table: the best first, the baseline marked, the header naming the swept keys
    lines = stdout.splitlines()
    assert lines[0].startswith("swept 8 parameter sets of AOA over 2 logs:")
    assert "miscompare.persistent_on" in lines[1] and "false alarms" in lines[1]
    assert lines[2].split()[:2] == ["1", ranked[0]["set"]]
    assert any(line.rstrip().endswith("*") or " config *" in line for line in lines[2:])
    summary = json.loads((out / "sweep.summary.json").read_text())
    assert summary["best"]["set"] == int(ranked[0]["set"])
    assert [e["status"] for e in summary["logs"]] == ["ok", "ok"]
    assert set(summary["explained"]) == set(GRID["product"]) | {"miscompare.persistent_off"}
    assert not list(out.glob(".sweep-parts*"))


def test_a_log_without_ground_truth_is_scored_on_what_is_observable(tmp_path, logs):
    grid = write_grid(tmp_path, {**GRID, "baseline": "tight"})
    out = tmp_path / "out"
    rc = main(["sweep", str(logs["plain"]), "-c", str(BENCH_YAML), "--grid", str(grid),
               "-o", str(out), "--weight", "false_alarm=2", "--weight", "degraded=0"])  # fmt: skip
    assert rc == 0
    sets = _read(out / "sweep.csv")
    assert len(sets) == 7  # the baseline is one of the sets
    tight = sets[0]
    assert tight["baseline"] == "1" and float(tight["max_deviation"]) == 0.0
    for r in sets:
        assert r["faults"] == r["missed"] == r["false_alarms"] == r["max_error"] == ""
        assert float(r["score"]) == 2 * int(r["declared"]) + float(r["max_deviation"])
        assert float(r["time_q4_s"]) + float(r["below4_s"]) == float(r["duration_s"])
    assert _read(out / "sweep.detections.csv") == []


def test_a_log_that_fails_is_named_and_the_others_are_kept(tmp_path, logs, capsys):
    bad = tmp_path / "cut.asc"
    bad.write_text("date Tue Nov 14 22:13:20.000 2023\nbase hex  timestamps absolute\n"
                   "Begin TriggerBlock\n   0.001000 1  101  Rx   d 8 00 00 x\n")  # fmt: skip
    missing = tmp_path / "gone.blf"
    grid = write_grid(tmp_path, GRID)
    out = tmp_path / "out"
    rc = main(["sweep", str(logs["bias"]), str(bad), str(missing), str(logs["split"]),
               "-c", str(BENCH_YAML), "--grid", str(grid), "-o", str(out)])  # fmt: skip
    assert rc == 1
    err = capsys.readouterr().err.splitlines()
    assert any(line.startswith(f"error: {bad}") for line in err)
    assert f"error: {missing}: no such log file" in err
    assert err[-1] == "error: 2 of 4 logs failed; the results are those of the other 2"
    sets = _read(out / "sweep.csv")
    assert {r["logs"] for r in sets} == {"2"}
    summary = json.loads((out / "sweep.summary.json").read_text())
    status = [(e["status"], e.get("reason", "")) for e in summary["logs"]]
    assert [s for s, _ in status] == ["ok", "failed", "failed", "ok"]
    assert status[1][1].startswith(str(bad))


def test_every_log_failing_is_exit_1_and_no_table(tmp_path, capsys):
    grid = write_grid(tmp_path, GRID)
    rc = main(["sweep", str(tmp_path / "none.blf"), "-c", str(BENCH_YAML), "--grid", str(grid),
               "-o", str(tmp_path / "out")])  # fmt: skip
    assert rc == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "error: every log failed (1); nothing to rank" in captured.err
    assert not (tmp_path / "out" / "sweep.csv").exists()


def test_a_grid_bigger_than_memory_is_split_into_blocks(tmp_path, logs, monkeypatch):
    assert engine.block_size(10_000, 4096, 10**9, 10**5) == 2500
    assert engine.block_size(10, 4096, 1, 10**5) == 1  # never refused: one set a block
    grid = write_grid(tmp_path, GRID)
    args = [str(logs["bias"]), "-c", str(BENCH_YAML), "--grid", str(grid)]
    assert main(["sweep", *args, "-o", str(tmp_path / "one")]) == 0
    per_lane = engine.bytes_per_lane(210)
    monkeypatch.setattr(engine, "available_memory", lambda: 3 * per_lane * 4)
    import gateway.tools.sweep.run as run_module

    monkeypatch.setattr(run_module, "available_memory", lambda: 3 * per_lane * 4)
    assert main(["sweep", *args, "-o", str(tmp_path / "split")]) == 0
    summary = json.loads((tmp_path / "split" / "sweep.summary.json").read_text())
    assert summary["run"]["block"] == 3 and summary["run"]["units"] == 3
    for name in ("sweep.csv", "sweep.logs.csv", "sweep.detections.csv"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "split" / name).read_bytes()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--weight", "speed=2"], "unknown weight 'speed'"),
        (["--weight", "missed"], "must be NAME=VALUE"),
        (["--weight", "missed=-1"], "missed: must be 0 or more"),
        (["--disturbance", "noize"], "error: --disturbance: unknown fault kind 'noize'"),
        (["--variable", "YAW"], "error: --variable: no variable 'YAW'"),
        (["--block", "0"], "must be 1 or more"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, logs, capsys, extra, message):
    grid = write_grid(tmp_path, GRID)
    try:
        rc = main(["sweep", str(logs["bias"]), "-c", str(BENCH_YAML), "--grid", str(grid),
                   "-o", str(tmp_path / "o"), *extra])  # fmt: skip
    except SystemExit as exc:  # argparse
        rc = exc.code
    assert rc == 2
    assert message in capsys.readouterr().err


def test_grid_errors_from_the_command(tmp_path, logs, capsys):
    grid = write_grid(
        tmp_path, {"variable": "AOA", "product": {"miscompare.persistent_on": [1.5, 0.9]}}
    )
    rc = main(["sweep", str(logs["bias"]), "-c", str(BENCH_YAML), "--grid", str(grid),
               "-o", str(tmp_path / "o")])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"error: {grid}: set 1 = product set 1: miscompare.persistent_on=0.9: "
        "miscompare.persistent_off: must be less than persistent_on (0.9) (got 1.0)"
    )
    grid = write_grid(tmp_path, {"product": {"miscompare.persistent_on": [2.0]}})
    rc = main(["sweep", str(logs["bias"]), "-c", str(BENCH_YAML), "--grid", str(grid),
               "-o", str(tmp_path / "o")])  # fmt: skip
    assert rc == 2
    assert "variable: the config has 3 variables (AOA, PITCH_RATE, AIRSPEED)" in (
        capsys.readouterr().err
    )


def test_without_dask_workers_name_the_extra_and_one_process_still_sweeps(
    tmp_path, logs, capsys, monkeypatch
):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed: ImportError
    grid = write_grid(tmp_path, GRID)
    args = [str(logs["bias"]), "-c", str(BENCH_YAML), "--grid", str(grid), "-o", str(tmp_path)]
    assert main(["sweep", *args, "--workers", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "error: --workers and --scheduler run the sweep on Dask, which is not installed "
        "(pip install 'quadvote[fleet]')"
    )
    assert main(["sweep", *args, "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "quadvote[fleet]" in capsys.readouterr().err
    assert main(["sweep", *args]) == 0


def test_plot_draws_the_two_keys_that_explain_most(tmp_path, logs):
    pytest.importorskip("matplotlib")
    grid = write_grid(tmp_path, GRID)
    out = tmp_path / "out"
    assert main(["sweep", str(logs["bias"]), "-c", str(BENCH_YAML), "--grid", str(grid),
                 "-o", str(out), "--plot"]) == 0  # fmt: skip
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "sweep.summary.json").read_text())
    shares = summary["explained"]
    top2 = sorted(shares, key=lambda k: -shares[k])[:2]
    assert summary["plot_axes"] == top2


def test_explained_share_is_the_correlation_ratio():
    from gateway.tools.sweep.report import explained

    values = np.array([[a, b] for a in (1, 2, 3) for b in (10, 20)], dtype=float)
    score = values[:, 0] * 2.0  # only the first key matters
    shares = explained(values, score)
    assert shares[0] == pytest.approx(1.0) and shares[1] == pytest.approx(0.0)


def test_the_baseline_lane_is_every_blocks_reference(gw):
    inputs, *_ = _synthetic(300)
    base = _aoa(gw)
    other = apply(base, [("miscompare.instant_threshold", 5.0)], "<x>")
    m = step_lanes(inputs, [base, other, base], None)
    assert m.max_deviation[0] == 0.0 and m.max_deviation[2] == 0.0
    assert m.max_deviation[1] > 0.0
