"""The scenario simulator: the paper's scenario bit for bit, each fault kind, format errors."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import yaml
from kit import BENCH_YAML, ROOT

from gateway.canbus.codec import decode
from gateway.cli import main
from gateway.core.scenario import paper_section4
from gateway.daemon.builder import load
from gateway.errors import ConfigError, InputError
from gateway.files.logs import read_logs
from gateway.tools.simulate import Simulation, load_scenario, parse_scenario, truth_paths

SCENARIOS = ROOT / "config" / "scenarios"


@pytest.fixture(scope="module")
def bench():
    gw = load(BENCH_YAML)
    return gw.config, gw.db


def scenario(text: str, name: str = "<test>"):
    return parse_scenario(yaml.safe_load(text), name, ROOT)


def sim_of(text: str, bench) -> Simulation:
    return Simulation(scenario(text), *bench)


def truth_table(sim: Simulation, variable: str = "AOA"):
    rows = [r for _, _, _, rows in sim.cycles() for r in rows if r.variable == variable]
    return {
        "x": np.array([r.values for r in rows]),
        "sent": np.array([r.sent for r in rows]),
        "valid": np.array([r.valid for r in rows]),
        "faults": [r.faults for r in rows],
        "truth": np.array([r.truth for r in rows]),
        "t": np.array([r.t for r in rows]),
    }


def test_paper_scenario_is_gateway_scenario_paper_section4_bit_for_bit(bench):
    sim = Simulation(load_scenario(SCENARIOS / "paper.yaml"), *bench)
    table = truth_table(sim)
    sc = paper_section4(rate_hz=100.0)
    assert table["x"].shape == sc.values.shape
    assert np.array_equal(table["x"], sc.values)  # exact, not approximately
    assert np.array_equal(table["t"], sc.t)
    assert table["valid"].all() and table["sent"].all()
    assert table["faults"][455] == ("", "spike", "", "")
    assert table["faults"][3600] == ("freeze", "saturation", "oscillation", "")


def test_paper_frames_carry_the_scenario_through_the_dbc(bench):
    config, db = bench
    sim = Simulation(load_scenario(SCENARIOS / "paper.yaml"), config, db)
    sc = paper_section4()
    msgs = {db.get_message_by_name(s.message).frame_id: (i, s) for i, s in enumerate(
        config.variable("AOA").sensors)}  # fmt: skip
    got = np.full(sc.values.shape, np.nan)
    times = []
    for n, (msg, t) in enumerate(sim.frames()):
        lane, sensor = msgs[msg.arbitration_id]
        values = decode(db.get_message_by_name(sensor.message), msg.data)
        got[n // 4, lane] = values[sensor.value]
        times.append(t)
        assert msg.timestamp == t
    assert len(times) == 4 * len(sc)
    assert times == sorted(times)
    assert times[0] - 1.7e9 == pytest.approx(0.001, abs=1e-6)
    assert times[4] - 1.7e9 == pytest.approx(0.011, abs=1e-6)
    step = db.get_message_by_name("AOA_1_Data").get_signal_by_name("AOA_1_Value").scale
    assert np.abs(got - sc.values).max() <= step / 2 + 1e-9


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_simulates(path, bench):
    from gateway.tools.simulate.spec import E2E_FAULTS

    spec = load_scenario(path)
    kinds = {f.kind for v in spec.variables for s in v.sensors for f in s.faults}
    if kinds & set(E2E_FAULTS):  # the E2E faults need E2E-protected sensors
        gw = load(ROOT / "config" / "bench-e2e.yaml")
        bench = (gw.config, gw.db)
    if spec.buses:  # the faults of redundant buses need a config with two
        gw = load(ROOT / "config" / "bench-dual.yaml")
        bench = (gw.config, gw.db)
    sim = Simulation(spec, *bench)
    n = sum(1 for _ in itertools.islice(sim.frames(), 4000))
    assert n > 0
    assert load_scenario(path).description


def test_one_scenario_per_fault_kind_is_shipped():
    from gateway.tools.simulate.spec import SENSOR_FAULTS, VARIABLE_FAULTS

    kinds = set()
    for path in SCENARIOS.glob("*.yaml"):
        spec = load_scenario(path)
        for var in spec.variables:
            kinds |= {f.kind for f in var.faults}
            kinds |= {f.kind for s in var.sensors for f in s.faults}
            assert (
                path.stem == "paper"
                or spec.buses
                or any(path.stem in {f.kind for f in (*var.faults, *s.faults)} for s in var.sensors)
            )
    assert kinds == set(SENSOR_FAULTS) | set(VARIABLE_FAULTS)


BASE = """
duration_s: 2
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    sensors:
"""


def test_value_faults(bench):
    sim = sim_of(
        BASE
        + """
      - faults: [{kind: bias, start_s: 0.5, end_s: 1.0, value: 1.0}]
      - faults: [{kind: stuck, start_s: 1.0}, {kind: bias, start_s: 0.2, end_s: 0.3, value: 9}]
      - value: {kind: ramp, from: 0.0, to: 2.0, start_s: 0.0, end_s: 2.0}
        faults: [{kind: stuck, start_s: 1.0}]
      - faults: [{kind: drift, start_s: 1.0, rate: 2.0}, {kind: saturation, start_s: 1.5,
                  limit: 10.0}]
""",
        bench,
    )
    x = truth_table(sim)["x"]
    assert x[49, 0] == 3.0 and x[50, 0] == 4.0 and x[100, 0] == 3.0
    assert x[25, 1] == 12.0 and x[150, 1] == 3.0  # stuck holds the value before it (3.0)
    assert x[99, 2] == pytest.approx(0.99) and (x[100:, 2] == x[99, 2]).all()
    assert x[125, 3] == pytest.approx(3.5) and (x[150:, 3] == 10.0).all()


def test_oscillation_noise_and_spike(bench):
    sim = sim_of(
        BASE
        + """
      - faults: [{kind: oscillation, start_s: 0, amplitude: 1.0, frequency_hz: 5}]
      - faults: [{kind: noise, sigma: 0.1}]
      - faults: [{kind: spike, start_s: 1.0, end_s: 1.02, value: -2}]
      - {offset: 0.5}
""",
        bench,
    )
    x = truth_table(sim)["x"]
    assert x[5, 0] == pytest.approx(3.0 + np.sin(2 * np.pi * 5 * 0.05))
    noise = x[:, 1] - 3.0
    assert 0.05 < noise.std() < 0.15 and abs(noise.mean()) < 0.05
    assert list(x[99:103, 2]) == [3.0, 1.0, 1.0, 3.0]
    assert (x[:, 3] == 3.5).all()
    again = truth_table(sim)["x"]
    assert np.array_equal(again, x)  # seeded: the same draws every time


def test_frame_faults(bench):
    sim = sim_of(
        BASE
        + """
      - faults: [{kind: dropout, start_s: 0.5, end_s: 1.0}]
      - faults: [{kind: invalid, start_s: 0.5, end_s: 0.6}]
      - faults: [{kind: late, start_s: 1.0, end_s: 1.1, delay_s: 0.025}]
      - faults: [{kind: dropout, start_s: 0, probability: 0.5}]
""",
        bench,
    )
    table = truth_table(sim)
    assert not table["sent"][50:100, 0].any() and table["sent"][:50, 0].all()
    assert not table["valid"][50:60, 1].any() and table["valid"][60:, 1].all()
    assert 60 < np.count_nonzero(table["sent"][:, 3]) < 140
    _, db = bench
    aoa3 = db.get_message_by_name("AOA_3_Data").frame_id
    aoa1 = db.get_message_by_name("AOA_1_Data").frame_id
    got = list(sim.frames())
    assert [t for _, t in got] == sorted(t for _, t in got)
    late = [t - 1.7e9 for m, t in got if m.arbitration_id == aoa3]
    assert late[100] == pytest.approx(1.0 + 0.001 + 0.025, abs=1e-6)
    # cycle 110 (on time, 1.101 s) overtakes the late frames of cycles 108 and 109
    assert [round(t, 3) for t in late[108:111]] == [1.101, 1.106, 1.111]
    assert sum(1 for m, _ in got if m.arbitration_id == aoa1) == 150


def test_split_moves_the_pairs_apart(bench):
    sim = sim_of(
        """
duration_s: 2
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    faults: [{kind: split, start_s: 1.0, separation: 3.0, pairs: [[1, 3], [2, 4]]}]
""",
        bench,
    )
    table = truth_table(sim)
    assert list(table["x"][100]) == [1.5, 4.5, 1.5, 4.5]
    assert table["faults"][100] == ("split",) * 4 and table["faults"][99] == ("",) * 4


def test_simulate_cli_writes_log_and_ground_truth_reproducibly(tmp_path, capsys):
    outs = []
    for name in ("a", "b"):
        out = tmp_path / f"{name}.blf"
        args = ["simulate", str(SCENARIOS / "dropout.yaml"), "-c", str(BENCH_YAML), "-o", str(out)]
        assert main(args) == 0
        outs.append(out)
    assert outs[0].read_bytes() == outs[1].read_bytes()
    csv_path, json_path = truth_paths(outs[0])
    assert csv_path.name == "a.truth.csv" and json_path.name == "a.faults.json"
    head, *rows = csv_path.read_text().splitlines()
    assert head.startswith("t,variable,truth,x1,x2,x3,x4,sent1")
    assert len(rows) == 2500
    faults = json.loads(json_path.read_text())["faults"]
    assert faults[0] == {
        "variable": "AOA", "signal": 1, "kind": "dropout", "start_s": 4.0, "end_s": 6.0,
        "first_cycle": 400, "end_cycle": 600, "args": {"probability": 1.0},
    }  # fmt: skip
    frames = list(read_logs([outs[0]]))
    assert len(frames) < 4 * 2500 and frames[0][1] == pytest.approx(1.7e9 + 0.001, abs=1e-6)
    assert "frames, 2500 cycles at 100 Hz" in capsys.readouterr().err


def test_simulate_asc_and_candump(tmp_path):
    for suffix in (".asc", ".log"):
        out = tmp_path / f"x{suffix}"
        args = ["simulate", str(SCENARIOS / "spike.yaml"), "-c", str(BENCH_YAML), "-o", str(out),
                "--no-truth"]  # fmt: skip
        assert main(args) == 0
        assert len(list(read_logs([out]))) == 4 * 1200
        assert not truth_paths(out)[0].exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("variables: {}", "<test>: duration_s: missing key"),
        ("duration_s: 1\nvariables: {}\nextra: 1", "variables: must name at least one variable"),
        ("duration_s: 1\nwhat: 2\nvariables: {AOA: {truth: {kind: constant, value: 1}}}",
         "<test>: what: unknown key"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: square, value: 1}}}",
         "variables.AOA.truth.kind: must be one of constant, ramp, sine, csv"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: constant}}}",
         "variables.AOA.truth.value: missing key"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: constant, value: 1}, sensors: "
         "[{faults: [{kind: drift, start_s: 0}]}]}}",
         "variables.AOA.sensors[0].faults[0].rate: give exactly one of rate"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: constant, value: 1}, sensors: "
         "[{faults: [{kind: bias, start_s: 0.5, end_s: 0.2, value: 1}]}]}}",
         "faults[0].end_s: must be greater than 0.5"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: constant, value: 1}, sensors: "
         "[{faults: [{kind: bias, value: 1, colour: red}]}]}}",
         "variables.AOA.sensors[0].faults[0].colour: unknown key"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: constant, value: 1}, sensors: "
         "[{}, {}, {}, {}, {}]}}",
         "variables.AOA.sensors: lists 5 sensors"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: sine, amplitude: 1}}}",
         "truth.frequency_hz: give exactly one of frequency_hz and rad_s"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: constant, value: 1}, faults: "
         "[{kind: split, separation: 1, pairs: [[1, 2], [2, 4]]}]}}",
         "variables.AOA.faults[0].pairs: must be two pairs of the lanes 1..4"),
        ("duration_s: 1\nvariables: {AOA: {truth: {kind: constant, value: 1}, sensors: "
         "[{faults: [{kind: dropout, probability: 1.5}]}]}}",
         "faults[0].probability: must be in (0, 1]"),
    ],
)  # fmt: skip
def test_scenario_errors_name_the_key(text, message):
    with pytest.raises(ConfigError) as err:
        scenario(text)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_scenario_against_the_config(bench):
    with pytest.raises(ConfigError, match=r"variables\.YAW: not a variable of .*bench\.yaml"):
        sim_of("duration_s: 1\nvariables: {YAW: {truth: {kind: constant, value: 1}}}", bench)
    sim = sim_of("duration_s: 1\nvariables: {AOA: {truth: {kind: constant, value: 99}}}", bench)
    with pytest.raises(InputError, match=r"t=0\.000 s: AOA lane 1: 99 does not fit signal"):
        list(sim.frames())


def test_csv_true_value(tmp_path, bench):
    (tmp_path / "flight.csv").write_text("t,aoa\n0,1.0\n1,3.0\n")
    spec = parse_scenario(
        yaml.safe_load(
            "duration_s: 2\nvariables: {AOA: {truth: {kind: csv, file: flight.csv, column: aoa}}}"
        ),
        "<test>",
        tmp_path,
    )
    table = truth_table(Simulation(spec, *bench))
    assert table["truth"][50] == pytest.approx(2.0) and table["truth"][150] == 3.0
    spec = parse_scenario(
        yaml.safe_load(
            "duration_s: 2\nvariables: {AOA: {truth: {kind: csv, file: flight.csv, column: x}}}"
        ),
        "<test>",
        tmp_path,
    )
    with pytest.raises(ConfigError, match="has no column 'x' \\(columns: t, aoa\\)"):
        Simulation(spec, *bench)
