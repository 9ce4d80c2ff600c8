"""The bench with E2E: config/bench-e2e.yaml, the simulator's protected sensor frames and
its E2E faults, declared by the gateway and counted per sensor and per reason.

The simulator protects its frames with the autosar-e2e library; here the library's own
check, not the gateway's code, says that they are right, and cantools decodes the
gateway's E2E status frame from the DBC as a client on the bus would.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import cantools
import e2e
import numpy as np
import pytest
import yaml
from kit import ROOT, VirtualGateway

from gateway.daemon.builder import load
from gateway.errors import ConfigError
from gateway.tools.simulate import Simulation, parse_scenario

BENCH_E2E = ROOT / "config" / "bench-e2e.yaml"
E2E_DBC = ROOT / "dbc" / "quadvote_e2e.dbc"

#: AOA lane 2 corrupted for 0.5 s, PITCH_RATE lane 3 stuck for 0.5 s
SCENARIO = """
duration_s: 3
start_s: 0
phase_s: 0.003
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    sensors:
      - {}
      - faults: [{kind: bad_crc, start_s: 1, end_s: 1.5}]
      - {offset: -0.1}
      - {offset: 0.05}
  PITCH_RATE:
    truth: {kind: constant, value: 1.0}
    sensors:
      - {}
      - {offset: 0.1}
      - faults: [{kind: frozen_counter, start_s: 2, end_s: 2.5}]
      - {offset: -0.1}
  AIRSPEED:
    truth: {kind: constant, value: 150.0}
"""


@pytest.fixture(scope="module")
def bench() -> Any:
    return load(BENCH_E2E)


def simulation(gw: Any, text: str = SCENARIO) -> Simulation:
    return Simulation(parse_scenario(yaml.safe_load(text), "<e2e test>", ROOT), gw.config, gw.db)


def test_the_simulator_sends_what_the_library_accepts(bench: Any) -> None:
    by_id = {m.frame_id: m.name for m in bench.db.messages}
    counters: dict[str, list[int]] = {}
    bad: list[tuple[str, float]] = []
    for msg, t in simulation(bench).frames():
        name = by_id[msg.arbitration_id]
        data = bytearray(msg.data)
        # profile 1, Data ID the frame id (both bytes), CRC byte 0, counter byte 1
        if not e2e.p01.e2e_p01_check(data, msg.arbitration_id):
            bad.append((name, t))
        counters.setdefault(name, []).append(data[1] & 0x0F)
    # only the corrupted frames fail the library's check, all of them
    assert {n for n, _ in bad} == {"AOA_2_Data"} and len(bad) == 50
    assert min(t for _, t in bad) == pytest.approx(1.003) and max(t for _, t in bad) < 1.5
    # every counter steps by one modulo 15 (profile 1 never sends 15), but the frozen one
    for name, seq in counters.items():
        steps = np.diff(seq) % 15
        if name == "PITCH_RATE_3_Data":
            assert (steps[199:249] == 0).all()  # frames 200..249 repeat frame 199's counter
            assert (np.delete(steps, range(199, 249)) == 1).all()
        else:
            assert (steps == 1).all(), name
        assert max(seq) == 14


def test_the_gateway_declares_the_faults_and_counts_them_per_reason(bench: Any) -> None:
    gw = VirtualGateway(bench.config)
    invalid: dict[tuple[str, int], list[float]] = {}
    pages = []
    events = []
    for step in gw.stepper.run(simulation(bench).frames(), until=3.0):
        inputs = gw.pipeline.last_inputs
        assert inputs is not None
        for v, lane in zip(*np.nonzero(~inputs.valid), strict=True):
            invalid.setdefault((gw.pipeline.names[v], int(lane) + 1), []).append(round(step.t, 3))
        events += step.result.events
        if step.status_due:
            pages += [f for f in gw.stepper.status_frames() if f.arbitration_id == 0x3F1]
    # input validity 0 for the sample of each refused frame: timer mode votes the frame
    # of cycle k at the deadline (k + 1) / 100
    t = [round(k / 100, 3) for k in range(301)]
    assert invalid == {
        # frames 100..149 with a wrong CRC, and frame 150: a counter jump (the sender
        # went on counting while the reference stood still)
        ("AOA", 2): t[101:152],
        # frames 200..249: the counter of frame 199 again, and again
        ("PITCH_RATE", 3): t[201:251],
    }
    report = gw.pipeline.e2e_report()
    assert report["AOA"][2] == {"ok": 249, "crc": 50, "repeated": 0, "jump": 1, "bad_counter": 0}
    assert report["PITCH_RATE"][3] == {
        "ok": 250,
        "crc": 0,
        "repeated": 50,
        "jump": 0,
        "bad_counter": 0,
    }
    assert report["AIRSPEED"][1]["ok"] == 300
    assert gw.pipeline.stats.e2e_failures == 101
    got = [(e.variable, e.signal, e.kind, e.state, e.detail) for e in events]
    # the record's rows: the failure with its reason, the pass with the counts
    for row in [
        ("AOA", 2, "e2e", "failed", "crc"),
        ("AOA", 2, "e2e", "failed", "jump"),
        ("AOA", 2, "e2e", "passed", "crc 50, repeated 0, jump 1, bad_counter 0"),
        ("PITCH_RATE", 3, "e2e", "failed", "repeated"),
        ("PITCH_RATE", 3, "e2e", "passed", "crc 0, repeated 50, jump 0, bad_counter 0"),
        ("AOA", 2, "flagged", "declared", ""),  # the voter's flagged-fault window (2.3.1)
        ("PITCH_RATE", 3, "flagged", "declared", ""),
    ]:
        assert row in got, row
    # the E2E status frame as a client decodes it with the bench's DBC files
    client = cantools.database.Database()
    for path in (ROOT / "dbc" / "quadvote.dbc", E2E_DBC):
        client.add_dbc_file(str(path))
    decoded = [client.decode_message(f.arbitration_id, f.data) for f in pages]
    assert [d["QV_E2EPage"] for d in decoded[:13]] == [
        f"{v}_{n}" for v in ("AOA", "PITCH_RATE", "AIRSPEED") for n in (1, 2, 3, 4)
    ] + ["AOA_1"]
    during = [d for d in decoded[110:140] if d["QV_E2EPage"] == "AOA_2"]
    assert during and all(d["AOA_2_E2EState"] == "Crc" for d in during)
    last = {str(d["QV_E2EPage"]): d for d in decoded[-12:]}
    assert last["AOA_2"] == {
        "QV_E2EPage": "AOA_2",
        "AOA_2_E2EState": "Ok",
        "AOA_2_E2ECrc": 50,
        "AOA_2_E2ERepeated": 0,
        "AOA_2_E2EJump": 1,
        "AOA_2_E2EBadCounter": 0,
    }
    assert last["PITCH_RATE_3"]["PITCH_RATE_3_E2ERepeated"] == 50
    assert last["AIRSPEED_4"]["AIRSPEED_4_E2EState"] == "Ok"


def test_e2e_faults_need_protected_sensors() -> None:
    gw = load(ROOT / "config" / "bench.yaml")
    with pytest.raises(ConfigError) as info:
        simulation(gw)
    assert str(info.value) == (
        "<e2e test>: variables.AOA.sensors[1].faults[0]: bad_crc needs a sensor with a CRC "
        f"(e2e profile 1 or 2); AOA lane 2 of {ROOT / 'config' / 'bench.yaml'} has none"
    )


def test_quadvote_dbc_writes_the_bench_e2e_additions(tmp_path: Path) -> None:
    """dbc/quadvote_e2e.dbc is what ``quadvote dbc`` writes from config/bench-e2e.yaml."""
    from gateway.cli import main

    shutil.copytree(ROOT / "config", tmp_path / "config")
    (tmp_path / "dbc").mkdir()
    shutil.copy(ROOT / "dbc" / "quadvote.dbc", tmp_path / "dbc")
    out = tmp_path / "dbc" / "quadvote_e2e.dbc"
    assert main(["dbc", "-c", str(tmp_path / "config" / "bench-e2e.yaml"), "-o", str(out)]) == 0
    assert out.read_text() == E2E_DBC.read_text()
    assert main(["check-config", "--strict", str(BENCH_E2E)]) == 0
