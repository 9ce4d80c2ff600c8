"""E2E in the gateway: protected inputs checked per sensor, protected outputs, Resets.

The sensors' frames are protected here by the autosar-e2e library itself, and the
gateway's protected outputs are checked by it, so the gateway's codec is tested
against an independent client.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import can
import e2e
import pytest
from kit import BENCH_YAML, ROOT, bench_dict, write_config

from gateway.canbus.check import check
from gateway.canbus.codec import InputEncoder
from gateway.canbus.dbc import load_config_dbc
from gateway.core.pipeline import Pipeline
from gateway.errors import ConfigError
from gateway.files.config import load_config

E2E_DBC = ROOT / "tests" / "fixtures" / "e2e.dbc"
GOOD = [3.4, 3.2, 3.0, 2.9]


def e2e_dict() -> dict[str, Any]:
    """One variable, AOA, on tests/fixtures/e2e.dbc: sensors, Reset and output protected."""
    data = bench_dict()
    aoa = data["variables"][0]
    aoa["e2e"] = {"profile": 1}
    aoa["output"] = {"message": "AOA_Vote", "e2e": {"profile": 1}}
    aoa.pop("reset", None)
    data.update(
        dbc=str(E2E_DBC),
        variables=[aoa],
        status=None,
        reset={"message": "QV_Reset", "signal": "QV_ResetAll", "e2e": {"profile": 1}},
    )
    return data


def e2e_config(tmp_path: Path, **edits: Any) -> Any:
    """:func:`e2e_dict` with ``edits``, written and loaded."""
    data = e2e_dict()
    data.update(edits)
    return load_config(write_config(tmp_path, data))


class Sensor:
    """One sensor lane as a real node would send it: cantools for the signals, the
    library for the E2E header (counter and CRC)."""

    def __init__(self, db: Any, name: str) -> None:
        self.msg = db.get_message_by_name(name)
        self.buf = bytearray(self.msg.length)

    def frame(self, **signals: float) -> can.Message:
        prefix = self.msg.name.removesuffix("_Data")
        values = {f"{prefix}_CRC": 0, f"{prefix}_Counter": self.buf[1] & 0x0F, **signals}
        self.buf[:] = self.msg.encode(values)
        e2e.p01.e2e_p01_protect(self.buf, self.msg.frame_id, increment_counter=True)
        return can.Message(
            arbitration_id=self.msg.frame_id, data=bytes(self.buf), is_extended_id=False
        )


def lane_frames(sensors: list[Sensor], values: list[float]) -> list[can.Message]:
    return [
        s.frame(**{f"AOA_{i + 1}_Value": v, f"AOA_{i + 1}_Valid": 1})
        for i, (s, v) in enumerate(zip(sensors, values, strict=True))
    ]


def test_protected_inputs_outputs_and_resets(tmp_path: Path) -> None:
    cfg = e2e_config(tmp_path)
    db = load_config_dbc(cfg)
    assert check(cfg, db).errors == []
    p = Pipeline(cfg, db)
    sensors = [Sensor(db, f"AOA_{n}_Data") for n in (1, 2, 3, 4)]
    out_counters, events = [], []
    last_lane2 = None
    for k in range(60):
        t = k * 0.01
        frames = lane_frames(sensors, GOOD)
        if 20 <= k < 25:  # lane 3 corrupted in transit for 5 frames
            bad = bytearray(frames[2].data)
            bad[3] ^= 0x01
            frames[2] = can.Message(
                arbitration_id=frames[2].arbitration_id, data=bad, is_extended_id=False
            )
        if 40 <= k < 44:  # lane 2 frozen: its last frame again and again
            frames[1] = last_lane2
        last_lane2 = frames[1]
        for f in frames:
            p.feed(f, t)
        res = p.step(t)
        events += res.events
        (vote,) = [f for f in res.frames if f.arbitration_id == 0x300]
        # the library, not the gateway's code, checks the gateway's output
        assert e2e.p01.e2e_p01_check(bytearray(vote.data), 0x300), k
        out_counters.append(vote.data[1] & 0x0F)
        valid = res.output.valid[0].tolist()
        if 20 <= k < 25:
            assert p.e2e_verdict[0, 2] != 0  # the corrupted sample: input validity 0 at the step
    assert out_counters == [k % 15 for k in range(60)]
    e2e_events = [(e.signal, e.state, e.detail, round(e.t, 2)) for e in events if e.kind == "e2e"]
    assert e2e_events == [
        (3, "failed", "crc", 0.2),
        # the sender went on counting meanwhile: its first good frame is a jump (the
        # corrupted frames did not move the reference), the next one in step again
        (3, "failed", "jump", 0.25),
        (3, "passed", "crc 5, repeated 0, jump 1, bad_counter 0", 0.26),
        (2, "failed", "repeated", 0.4),
        (2, "failed", "jump", 0.44),
        (2, "passed", "crc 0, repeated 4, jump 1, bad_counter 0", 0.45),
    ]
    report = p.e2e_report()["AOA"]
    assert report[3] == {"ok": 54, "crc": 5, "repeated": 0, "jump": 1, "bad_counter": 0}
    assert report[2]["repeated"] == 4 and report[1]["ok"] == 60
    assert p.stats.e2e_failures == 11
    # 6 and 5 invalid samples in a 10-cycle window: the voter flags lanes 3 and 2 (2.3.1)
    assert valid == [True, False, False, True]
    assert ("flagged", 3, "declared") in [(e.kind, e.signal, e.state) for e in events]

    # Resets: from a protected frame, accepted; from a corrupted one, refused
    reset = Sensor(db, "QV_Reset")
    for k, (bit, corrupt) in enumerate([(0, False), (1, True), (0, False), (1, False)]):
        f = reset.frame(QV_ResetAll=bit)
        if corrupt:
            data = bytearray(f.data)
            data[2] ^= 0x02
            f = can.Message(arbitration_id=0xA0, data=data, is_extended_id=False)
        p.feed(f, 1.0 + k * 0.01)
    got = [(e.state, e.detail) for e in p.step(1.05).events if e.kind == "reset"]
    assert got == [
        ("refused", "QV_Reset.QV_ResetAll: the frame failed its E2E check (crc)"),
        ("applied", "QV_Reset.QV_ResetAll"),
    ]


def test_a_frozen_bench_sensor_is_seen_by_its_alive_counter(tmp_path: Path) -> None:
    """Probe: the bench sensors carry a counter nothing checked: a frozen sender went unseen."""
    data = bench_dict()
    data["reset"] = None
    for var in data["variables"]:
        var["reset"] = None
    data["variables"][0]["e2e"] = {"profile": "alive"}
    cfg = load_config(write_config(tmp_path, data))
    db = load_config_dbc(cfg)
    assert check(cfg, db).errors == []
    p, enc = Pipeline(cfg, db), InputEncoder(cfg, db)
    events = []
    frozen = None
    for k in range(300):
        t = k * 0.01
        for v in range(3):
            frames = enc.encode(
                v, [GOOD, [1.0, 1.1, 1.2, 1.3], [150.0, 151.0, 150.5, 150.2]][v], [True] * 4
            )
            if v == 0 and k >= 50:  # lane 4 freezes: the same frame from now on
                frozen = frozen or frames[3]
                frames[3] = frozen
            for f in frames:
                p.feed(f, t)
        events += p.step(t).events
    assert ("AOA", 4, "e2e", "failed", "repeated") in [
        (e.variable, e.signal, e.kind, e.state, e.detail) for e in events
    ]
    # the frozen lane is invalid from its second repeat on, and the voter drops it
    assert ("AOA", 4, "valid", "lost") in [(e.variable, e.signal, e.kind, e.state) for e in events]
    assert p.e2e_report()["AOA"][4]["repeated"] == 249


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (
            lambda d: d["variables"][0]["e2e"].update(profile=3),
            r"e2e\.profile: must be 1, 2 or alive",
        ),
        (
            lambda d: d["variables"][0]["e2e"].update(crc="X"),
            r"variables\[0\]\.e2e\.crc: unknown key",
        ),
        (
            lambda d: d["variables"][0]["sensors"][0].update(crc="AOA_1_Counter"),
            None,  # caught by the DBC check below
        ),
        (
            lambda d: d["variables"][0]["e2e"].update(profile=2),
            r"variables\[0\]\.e2e\.data_id_list: missing key",
        ),
        (
            lambda d: d["variables"][0]["e2e"].update(max_delta_counter=15),
            r"e2e\.max_delta_counter: must be at most 14",
        ),
        (
            lambda d: d["variables"][0]["output"]["e2e"].update(profile="alive"),
            r"output\.e2e\.profile: must be 1 or 2 for an output",
        ),
    ],
)
def test_e2e_config_errors(tmp_path: Path, edit: Any, pattern: str | None) -> None:
    data = e2e_dict()
    edit(data)
    path = write_config(tmp_path, data)
    if pattern is None:
        cfg = load_config(path)
        (problem,) = check(cfg, load_config_dbc(cfg)).errors
        assert str(problem) == (
            "variables[0].e2e: CRC signal AOA_1_Counter must be an unsigned 8-bit signal "
            "filling one byte"
        )
        return
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert re.search(pattern, str(info.value)), str(info.value)


def test_check_config_refuses_an_unprotected_reset_and_a_misplaced_header(tmp_path: Path) -> None:
    cfg = e2e_config(tmp_path, reset={"message": "QV_Reset", "signal": "QV_ResetAll"})
    found = [str(p) for p in check(cfg, load_config_dbc(cfg)).errors]
    assert found == [
        "reset: the Reset source QV_Reset is not E2E-protected while inputs are: every Reset "
        "from it would be refused (give it e2e:)"
    ]
    # the bench DBC's sensors carry the header where AUTOSAR puts it: CRC byte 0, the
    # counter in the low nibble of byte 1; a counter elsewhere is refused
    data = bench_dict()
    data["reset"] = None
    for var in data["variables"]:
        var["reset"] = None
    data["variables"][0]["e2e"] = {"profile": 1}
    cfg = load_config(write_config(tmp_path, data, "b.yaml"))
    assert check(cfg, load_config_dbc(cfg)).errors == []
    data["variables"][0]["sensors"][1]["counter"] = "AOA_2_Valid"
    cfg = load_config(write_config(tmp_path, data, "b.yaml"))
    found = [str(p) for p in check(cfg, load_config_dbc(cfg)).errors]
    assert found == [
        "variables[0].e2e: counter signal AOA_2_Valid must be the 4 low bits of byte 1, the "
        "byte after the CRC (E2E profile 1)"
    ]
    assert BENCH_YAML.exists()
