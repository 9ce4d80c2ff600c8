"""``quadvote dbc`` and gateway.canbus.dbcgen: ids, layout, scaling, and the refusals."""

from __future__ import annotations

import shutil
from pathlib import Path

import cantools
import pytest
import yaml
from kit import BENCH_DBC, BENCH_YAML, ROOT, bench_dict, write_config

from gateway.canbus import dbcgen
from gateway.canbus.check import check
from gateway.canbus.dbc import load_config_dbc, load_dbc, load_dbcs
from gateway.cli import main
from gateway.errors import DbcError
from gateway.files.config import load_config

FIXTURES = ROOT / "tests" / "fixtures" / "dbc"


@pytest.fixture()
def vw(tmp_path: Path) -> Path:
    """A copy of the vw_mqb example without its generated DBC."""
    for name in ("vw_mqb.dbc", "vw_mqb.yaml"):
        shutil.copy(FIXTURES / name, tmp_path / name)
    shutil.copytree(FIXTURES / "params", tmp_path / "params")
    return tmp_path / "vw_mqb.yaml"


def edit(path: Path, change) -> Path:
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_generate_then_check(vw: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = vw.parent / "vw_mqb_quadvote.dbc"
    assert main(["dbc", "-c", str(vw), "-o", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"wrote {out}: 3 message(s)"
    assert err[1] == (
        "  WHEEL_SPEED_Vote 0x300 (8 bytes, 27 signals; voted and faded 16 bits unsigned at "
        "0.0075 Unit_KiloMeterPerHour for 0..300)"
    )
    assert err[2:] == [
        "  QV_Reset 0x301 (1 byte, 1 signal)",
        "  QV_Status 0x302 (8 bytes, 9 signals)",
    ]
    assert main(["check-config", str(vw)]) == 0  # vw_mqb.yaml lists the file already
    db = cantools.database.load_file(str(out), strict=True)
    vote = db.get_message_by_name("WHEEL_SPEED_Vote")
    assert vote.cycle_time == 20 and vote.senders == ["QUADVOTE"]
    voted = vote.get_signal_by_name("WHEEL_SPEED_Voted")
    assert (voted.start, voted.length, voted.is_signed, voted.scale) == (0, 16, False, 0.0075)
    assert (voted.minimum, voted.maximum, voted.unit) == (0, 300, "Unit_KiloMeterPerHour")
    starts = {s.name: s.start for s in vote.signals}
    assert starts["WHEEL_SPEED_Quality"] == 32 and starts["WHEEL_SPEED_Valid1"] == 36
    assert starts["WHEEL_SPEED_Miscompare1"] == 40 and starts["WHEEL_SPEED_Counter"] == 60
    assert vote.get_signal_by_name("WHEEL_SPEED_Valid3").choices[0] == "Invalid"
    assert "WHEEL_SPEED_Inst1" not in starts  # not generated unless the config names it
    reset = db.get_message_by_name("QV_Reset")
    assert reset.cycle_time is None  # sent on event (GenMsgSendType)
    assert reset.dbc.attributes["GenMsgSendType"].value == 1
    # every id is free of the input DBC
    inputs = {m.frame_id for m in load_dbc(vw.parent / "vw_mqb.dbc", strict=False).messages}
    assert not inputs & {m.frame_id for m in db.messages}


def test_regenerating_is_stable_and_reports_a_file_not_yet_listed(
    vw: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    edit(vw, lambda d: d.update(dbc=["vw_mqb.dbc"]))
    out = vw.parent / "outputs.dbc"
    assert main(["dbc", "-c", str(vw), "-o", str(out)]) == 0
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"add it to {vw}: dbc: [vw_mqb.dbc, outputs.dbc]"
    )
    first = out.read_bytes()
    assert main(["dbc", "-c", str(vw), "-o", str(out)]) == 0  # ours: overwritten, same bytes
    assert out.read_bytes() == first


def test_frame_ids_as_given(vw: Path) -> None:
    def ids(d: dict) -> None:
        d["variables"][0]["output"] = {"message": "WHEEL_SPEED_Vote", "frame_id": 0x18FF0010}
        d["status"] = {"message": "QV_Status", "frame_id": 0x7F0}
        d["reset"]["frame_id"] = 0x300

    edit(vw, ids)
    out = vw.parent / "vw_mqb_quadvote.dbc"
    assert main(["dbc", "-c", str(vw), "-o", str(out)]) == 0
    db = cantools.database.load_file(str(out))
    vote = db.get_message_by_name("WHEEL_SPEED_Vote")
    assert vote.frame_id == 0x18FF0010 and vote.is_extended_frame
    assert db.get_message_by_name("QV_Status").frame_id == 0x7F0
    assert db.get_message_by_name("QV_Reset").frame_id == 0x300
    assert main(["check-config", str(vw)]) == 0


def test_a_given_id_an_input_uses_is_refused(vw: Path, capsys: pytest.CaptureFixture[str]) -> None:
    edit(vw, lambda d: d.update(status={"message": "QV_Status", "frame_id": 0x0B2}))  # ESP_19
    assert main(["dbc", "-c", str(vw), "-o", str(vw.parent / "vw_mqb_quadvote.dbc")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {vw}: status.frame_id: frame_id 0xB2 of QV_Status is already the id of a "
        f"message of an input DBC"
    )


def test_refusals(vw: Path, capsys: pytest.CaptureFixture[str]) -> None:
    foreign = vw.parent / "vw_mqb.dbc"
    assert main(["dbc", "-c", str(vw), "-o", str(foreign)]) == 2
    assert "vw_mqb.dbc: exists and was not written by quadvote dbc" in capsys.readouterr().err
    out = vw.parent / "vw_mqb_quadvote.dbc"
    assert main(["dbc", "-c", str(vw), "-o", str(out)]) == 0
    edit(vw, lambda d: d.update(dbc=["vw_mqb.dbc", "vw_mqb_quadvote.dbc", "more.dbc"]))
    shutil.copy(out, vw.parent / "more.dbc")  # written by us, but another name
    capsys.readouterr()
    assert main(["dbc", "-c", str(vw), "-o", str(vw.parent / "third.dbc")]) == 2
    assert "more.dbc: message WHEEL_SPEED_Vote is also defined in" in capsys.readouterr().err
    edit(vw, lambda d: d.update(dbc=["vw_mqb.dbc", "vw_mqb_quadvote.dbc"]))
    assert main(["dbc", "-c", str(vw), "-o", str(vw.parent / "third.dbc")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {vw}: nothing to generate: every output, status and Reset message is already "
        f"in vw_mqb.dbc, vw_mqb_quadvote.dbc"
    )
    edit(vw, lambda d: d["variables"][0]["sensors"][0].update(message="ESP_99"))
    assert main(["dbc", "-c", str(vw), "-o", str(vw.parent / "third.dbc")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {vw}: variables[0].sensors[0].message (ESP_99): sensor messages must be in the "
        f"input DBC files (quadvote dbc makes only quadvote's own frames)"
    )


def test_first_id_is_parsed(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["dbc", "-c", "x.yaml", "-o", "x.dbc", "--first-id", "0x900"])
    assert "must be a standard id, 0..0x7FF" in capsys.readouterr().err


def test_a_classic_frame_too_small_for_the_layout(
    vw: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    def wide(d: dict) -> None:
        d["variables"][0]["output"] = {"inst": [f"I{i}" for i in range(4)],
                                       "osc_possible": [f"P{i}" for i in range(4)]}  # fmt: skip

    edit(vw, wide)
    out = vw.parent / "vw_mqb_quadvote.dbc"
    assert main(["dbc", "-c", str(vw), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"error: {vw}: variables[0].output: the output of WHEEL_SPEED needs 72 bits (voted and "
        f"faded 16 bits unsigned at 0.0075 Unit_KiloMeterPerHour for 0..300): more than a "
        f"classic CAN frame; set bus.fd: true, or switch roles off (faded: null, ...)"
    )
    assert not out.exists()
    edit(vw, lambda d: d["bus"].update(fd=True))
    assert main(["dbc", "-c", str(vw), "-o", str(out)]) == 0
    vote = cantools.database.load_file(str(out)).get_message_by_name("WHEEL_SPEED_Vote")
    assert vote.length == 12
    assert {"I0", "P3"} <= {s.name for s in vote.signals}


def test_value_format() -> None:
    db = load_dbc(BENCH_DBC)
    aoa = [db.get_message_by_name(f"AOA_{n}_Data").get_signal_by_name(f"AOA_{n}_Value")
           for n in (1, 2, 3, 4)]  # fmt: skip
    fmt = dbcgen.value_format(-30.0, 45.0, aoa, [1.0], "deg")
    assert (fmt.scale, fmt.bits, fmt.signed, fmt.minimum, fmt.maximum) == (0.01, 14, True, -30, 45)
    # the range always holds 0 (the voted value before the first valid sample)
    fmt = dbcgen.value_format(100.0, 600.0, aoa, [1.0], "kt")
    assert (fmt.minimum, fmt.maximum, fmt.signed) == (0.0, 600.0, False)
    # a float input: a hundredth of the finest threshold, rounded down to a power of ten
    floats = (
        cantools.database.load_string(
            'VERSION ""\nBU_: A\nBO_ 1 F: 8 A\n SG_ x : 0|32@1- (1,0) [0|0] "" A\n'
            "SIG_VALTYPE_ 1 x : 1;\n",
            database_format="dbc",
        )
        .get_message_by_name("F")
        .signals
    )
    assert floats[0].is_float
    fmt = dbcgen.value_format(-10.0, 10.0, floats, [2.0, 0.35, 1.5], "")
    assert fmt.scale == pytest.approx(0.001) and fmt.bits == 15 and fmt.signed


def test_the_bench_dbc_is_what_the_generator_makes_of_bench_yaml() -> None:
    """The gateway's frames of dbc/quadvote.dbc are the generator's output for config/bench.yaml
    with the bench's sensor frames as the input DBC (what dbc/generate.py does)."""
    cfg = load_config(BENCH_YAML)
    full = load_dbc(BENCH_DBC)
    own = {v.output.message for v in cfg.variables} | {"QV_Status", "QV_Reset"}
    inputs = cantools.database.can.Database(
        messages=[m for m in full.messages if m.name not in own]
    )
    for m in dbcgen.plan(cfg, inputs, nodes=dbcgen.Nodes("QUADVOTE", ("FCC",), "MAINT")):
        have = full.get_message_by_name(m.name)
        assert (have.frame_id, have.length) == (m.frame_id, m.length)
        got = [(s.name, s.start, s.length, s.is_signed, s.scale) for s in have.signals]
        want = [(s.name, s.start, s.length, s.signed, s.scale) for s in m.signals]
        assert sorted(got) == sorted(want), m.name


def test_generated_outputs_pass_the_checks_for_every_fixture() -> None:
    for name in ("vw_mqb", "tesla_model3_party", "abs", "multiplex_2"):
        cfg = load_config(FIXTURES / f"{name}.yaml")
        assert check(cfg, load_config_dbc(cfg)).errors == []
        inputs = load_dbcs(cfg.dbc_files[:1], cfg.dbc_strict)
        assert [m.name for m in dbcgen.plan(cfg, inputs)][1:] == ["QV_Reset", "QV_Status"]


def test_missing_sensor_message_in_plan(tmp_path: Path) -> None:
    data = bench_dict()
    cfg = load_config(write_config(tmp_path, data))
    with pytest.raises(DbcError, match=r"sensors\[0\]\.message \(AOA_1_Data\): sensor messages"):
        dbcgen.plan(cfg, cantools.database.can.Database())
