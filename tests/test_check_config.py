"""Checks of a config against its DBC, and ``quadvote check-config`` exit codes."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from kit import BENCH16_YAML, BENCH_DBC, BENCH_YAML, bench_dict, write_config

from gateway.canbus.check import check, require_valid
from gateway.canbus.dbc import load_config_dbc, load_dbc
from gateway.cli import main
from gateway.errors import DbcError
from gateway.files.config import load_config


def report_for(tmp_path: Path, data: dict):
    cfg = load_config(write_config(tmp_path, data))
    return check(cfg, load_config_dbc(cfg))


def errors(tmp_path: Path, data: dict) -> list[str]:
    return [str(p) for p in report_for(tmp_path, data).errors]


def test_shipped_configs_are_clean() -> None:
    for path in (BENCH_YAML, BENCH16_YAML, Path("gateway/data/demo.yaml")):
        cfg = load_config(path)
        report = check(cfg, load_config_dbc(cfg))
        assert report.errors == [] and report.warnings == [], (path, report)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (
            lambda d: d["variables"][1]["sensors"][2].update(value="PITCH_RATE_3_Valu"),
            r"^variables\[1\]\.sensors\[2\]\.value: signal 'PITCH_RATE_3_Valu' is not in message "
            r"PITCH_RATE_3_Data \(did you mean 'PITCH_RATE_3_Value'\?\)$",
        ),
        (
            lambda d: d["variables"][0]["sensors"][0].update(message="AOA_1_Date"),
            r"^variables\[0\]\.sensors\[0\]\.message: message 'AOA_1_Date' is not in "
            r"quadvote\.dbc \(did you mean 'AOA_1_Data'\?\)$",
        ),
        (
            lambda d: d["variables"][0]["output"].update(message="AOA_Vot"),
            r"^variables\[0\]\.output\.message: message 'AOA_Vot' is not in",
        ),
        (
            lambda d: d["variables"][0]["output"].update(faded="AOA_Fade"),
            r"^variables\[0\]\.output\.faded: signal 'AOA_Fade' is not in message AOA_Vote",
        ),
        (
            lambda d: d["variables"][0]["output"].update(
                quality="AOA_Voted", voted="AOA_Faded", faded=None
            ),
            r"^variables\[0\]\.output\.quality: signal AOA_Voted must be an unscaled integer",
        ),
        (
            lambda d: d["variables"][0]["output"].update(
                split_confirmed="AOA_Counter", counter=None
            ),
            r"^variables\[0\]\.output\.split_confirmed: signal AOA_Counter must be a 1-bit",
        ),
        (
            lambda d: d["variables"][0]["output"].update(reset="AOA_Valid1"),
            r"^variables\[0\]\.output\.reset: signal AOA_Valid1 is also "
            r"variables\[0\]\.output\.valid\[0\]$",
        ),
        (
            lambda d: d["variables"][0]["output"].update(message="AOA_1_Data"),
            r"^variables\[0\]\.output\.message: AOA_1_Data is sent by quadvote but is also an "
            r"input \(variables\[0\]\.sensors\[0\]\)$",
        ),
        (
            lambda d: d["variables"][1]["output"].update(message="AOA_Vote", prefix="AOA"),
            r"^variables\[1\]\.output\.message: AOA_Vote \(0x300\) is already the output of "
            r"variables\[0\]\.output\.message$",
        ),
        (
            lambda d: d.update(status="AOA_Vote"),
            r"^status\.message: AOA_Vote \(0x300\) is already the output of variables\[0\]",
        ),
        (
            lambda d: d.update(status="QV_Reset"),
            r"^status\.message: QV_Reset is sent by quadvote but is also an input",
        ),
        (
            lambda d: d.update(status={"message": "QV_Status", "signals": {"overruns": "QV_Ovr"}}),
            r"^status\.signals\.overruns: signal 'QV_Ovr' is not in message QV_Status "
            r"\(did you mean 'QV_Overruns'\?\)$",
        ),
        (
            lambda d: d["variables"][2]["reset"][1].update(signal="QV_Reset_AIRSPED"),
            r"^variables\[2\]\.reset\[1\]\.signal: signal 'QV_Reset_AIRSPED' is not in message "
            r"QV_Reset \(did you mean 'QV_Reset_AIRSPEED'\?\)$",
        ),
        (
            lambda d: d["variables"][0]["sensors"][1].update(
                validity="AOA_2_Value", value="AOA_2_Counter"
            ),
            r"^variables\[0\]\.sensors\[1\]\.validity: signal AOA_2_Value must be an unscaled",
        ),
        (
            lambda d: d["variables"][0]["sensors"][1].update(valid_values=[3]),
            r"^variables\[0\]\.sensors\[1\]\.valid_values: signal AOA_2_Valid \(0\.\.1\) can never",
        ),
    ],
)
def test_errors_name_the_key(tmp_path: Path, edit, pattern: str) -> None:
    data = bench_dict()
    edit(data)
    found = errors(tmp_path, data)
    assert any(re.search(pattern, e) for e in found), found


def test_value_signal_must_hold_the_range_limits(tmp_path: Path) -> None:
    data = bench_dict()
    # AOA_1_Value: 16 bit, 0.01 deg -> +-327.67; the voter's limits beyond that
    data["variables"][0]["params"] = _aoa_params(lower=-400.0, upper=45.0)
    found = errors(tmp_path, data)
    assert any(
        e.startswith(
            "variables[0].sensors[0].value: signal AOA_1_Value can carry -327.68..327.67 "
            "only; the voter's range limits of AOA are -400..45"
        )
        for e in found
    ), found


def test_dbc_range_narrower_than_limits_is_a_warning(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][0]["params"] = _aoa_params(lower=-100.0, upper=45.0)  # DBC [-90|90]
    report = report_for(tmp_path, data)
    texts = [str(w) for w in report.warnings]
    assert any("specified [-90|90] in the DBC, narrower" in w for w in texts), texts


def test_timeout_warnings(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][0]["timeout_s"] = 0.5
    data["variables"][1]["sensors"][0]["timeout_s"] = 0.005 * 2 + 0.001  # >= a cycle: ok
    texts = [str(w) for w in report_for(tmp_path, data).warnings]
    assert any(
        t.startswith("variables[0].sensors[0].timeout_s: 0.5 s is more than 10 cycles")
        for t in texts
    ), texts


def test_fd_message_needs_fd_bus(tmp_path: Path) -> None:
    dbc = tmp_path / "fd.dbc"
    text = BENCH_DBC.read_text().replace(
        "BO_ 768 AOA_Vote: 8 QUADVOTE", "BO_ 768 AOA_Vote: 12 QUADVOTE"
    )
    dbc.write_text(text)
    data = bench_dict()
    data["dbc"] = str(dbc)
    found = errors(tmp_path, data)
    assert any(
        e == "variables[0].output.message: message AOA_Vote (12 bytes) needs a CAN FD bus "
        "(bus.fd: true)"
        for e in found
    ), found
    data["bus"]["fd"] = True
    assert errors(tmp_path, data) == []


def test_duplicate_frame_ids_in_the_dbc(tmp_path: Path) -> None:
    dbc = tmp_path / "dup.dbc"
    dbc.write_text(BENCH_DBC.read_text().replace("BO_ 258 AOA_2_Data", "BO_ 257 AOA_2_Data"))
    data = bench_dict()
    data["dbc"] = str(dbc)
    cfg = load_config(write_config(tmp_path, data))
    with pytest.raises(DbcError):
        require_valid(cfg, load_config_dbc(cfg))


def test_bad_dbc_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 1 X: 8 Y\n SG_ a : 0|8@1+ (1,0) [0|1 "" Z\n')
    with pytest.raises(DbcError, match=r"bad\.dbc: cannot load the DBC: .*Invalid syntax"):
        load_dbc(bad)
    with pytest.raises(DbcError, match=r"nope\.dbc: no such DBC file"):
        load_dbc(tmp_path / "nope.dbc")


def test_require_valid_raises_the_first_error(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][0]["sensors"][0]["value"] = "X"
    data["variables"][0]["sensors"][1]["value"] = "Y"
    cfg = load_config(write_config(tmp_path, data))
    with pytest.raises(
        DbcError,
        match=r"gw\.yaml: variables\[0\]\.sensors\[0\]\.value: .*"
        r"\(and 1 more\)$",
    ):
        require_valid(cfg, load_config_dbc(cfg))


# ------------------------------------------------------------------------------ the CLI


def test_cli_ok(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-config", str(BENCH_YAML)]) == 0
    out = capsys.readouterr()
    lines = out.out.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].endswith(
        "OK: 3 variable(s) (AOA, PITCH_RATE, AIRSPEED), 12 input frames, "
        "status QV_Status (0x3F0), health QV_Health (0x3F2), socketcan vcan0, 100 Hz timer mode"
    )
    assert out.err == ""


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = bench_dict()
    data["variables"][1]["sensors"][2]["value"] = "PITCH_RATE_3_Valu"
    path = write_config(tmp_path, data)
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == (
        f"error: {path}: variables[1].sensors[2].value: signal 'PITCH_RATE_3_Valu' is not in "
        f"message PITCH_RATE_3_Data (did you mean 'PITCH_RATE_3_Value'?)"
    )
    assert err[-1] == f"error: {path}: 1 error"


def test_cli_config_error_and_missing_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bench_dict()
    data["rate_hz"] = "x"
    assert main(["check-config", str(write_config(tmp_path, data))]) == 2
    assert "rate_hz: must be a number" in capsys.readouterr().err
    assert main(["check-config", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml: cannot read" in capsys.readouterr().err


def test_cli_warnings_and_strict(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = bench_dict()
    data["variables"][0]["timeout_s"] = 0.5
    path = write_config(tmp_path, data)
    assert main(["check-config", str(path)]) == 0
    out = capsys.readouterr()
    assert "warning:" in out.err and "4 warning(s)" in out.out
    assert main(["check-config", "--strict", str(path)]) == 1


def test_cli_missing_dbc(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = bench_dict()
    shutil.copy(BENCH_DBC, tmp_path / "q.dbc")
    data["dbc"] = "q.dbc"
    assert main(["check-config", str(write_config(tmp_path, data))]) == 0
    (tmp_path / "q.dbc").unlink()
    assert main(["check-config", str(tmp_path / "gw.yaml")]) == 2
    assert "q.dbc: no such DBC file" in capsys.readouterr().err


def _aoa_params(lower: float, upper: float) -> dict:
    import yaml

    p = yaml.safe_load((BENCH_YAML.parent / "params" / "aoa.yaml").read_text())
    p["range"].update(lower=lower, upper=upper)
    return p


def test_cli_on_a_parameter_file_says_what_it_is(capsys: pytest.CaptureFixture[str]) -> None:
    params = BENCH_YAML.parent / "params" / "paper.yaml"
    assert main(["check-config", str(params)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {params}: this is a voter parameter file (rate_hz, flagged,")
    assert f"check it with `quadvote check-config --params {params}`" in err
    assert "\n" not in err
    assert main(["check-config", "--params", str(params)]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"{params}: OK: voter parameters at 100 Hz, range -10..10")


def test_cli_params_errors_name_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "p.yaml"
    text = (BENCH_YAML.parent / "params" / "paper.yaml").read_text()
    bad.write_text(text.replace("upper: 10.0", "upper: -20.0"))
    assert main(["check-config", "--params", str(bad)]) == 2
    assert "range.lower: must be less than upper (-20)" in capsys.readouterr().err


# ------------------------------------------------------------ DBC files you did not write

FIXTURES = BENCH_YAML.parent.parent / "tests" / "fixtures" / "dbc"


def _fixture(name: str) -> dict:
    import yaml

    data = yaml.safe_load((FIXTURES / f"{name}.yaml").read_text())
    data["dbc"] = [str(FIXTURES / p) for p in data["dbc"]]
    for var in data["variables"]:
        var["params"] = str(FIXTURES / var["params"])
    return data


def test_a_validity_in_another_message_is_reported_before_any_reuse(tmp_path: Path) -> None:
    data = _fixture("tesla_model3_party")
    for s in data["variables"][0]["sensors"]:
        s["validity"] = "ESP_wheelSpeedsQF"
    found = errors(tmp_path, data)
    assert len(found) == 4, found
    assert found[0] == (
        "variables[0].sensors[0].validity: signal 'ESP_wheelSpeedsQF' is not in message "
        "ESP_wheelSpeeds; it is in ESP_B (0x155): write validity: {message: ESP_B, signal: "
        "ESP_wheelSpeedsQF}"
    )
    assert not any("is also" in e for e in found)


def test_a_validity_read_by_several_lanes_must_say_shared(tmp_path: Path) -> None:
    data = _fixture("tesla_model3_party")
    for s in data["variables"][0]["sensors"]:
        s["validity"] = {"message": "ESP_B", "signal": "ESP_wheelSpeedsQF"}
    found = errors(tmp_path, data)
    assert found[0] == (
        "variables[0].sensors[1].validity: signal ESP_B.ESP_wheelSpeedsQF is also "
        "variables[0].sensors[0].validity; if one signal serves several lanes, say so in each: "
        "validity: {message: ESP_B, signal: ESP_wheelSpeedsQF, shared: true}"
    )
    assert len(found) == 3
    # shared in one lane only is still an accident for the others
    data["variables"][0]["sensors"][0]["validity"]["shared"] = True
    assert len(errors(tmp_path, data)) == 3


def test_signals_read_twice(tmp_path: Path) -> None:
    data = bench_dict()
    lanes = data["variables"][0]["sensors"]
    lanes[3].update(value="AOA_1_Value", message="AOA_1_Data")
    lanes[1].update(validity="AOA_2_Counter", valid_values=[1])
    lanes[2].update(validity={"message": "AOA_2_Data", "signal": "AOA_2_Counter", "shared": True})
    found = errors(tmp_path, data)
    value = "variables[0].sensors[3].value: signal AOA_1_Data.AOA_1_Value is also "
    assert f"{value}variables[0].sensors[0].value" in found
    validity = (
        "variables[0].sensors[2].validity: signal AOA_2_Data.AOA_2_Counter is also "
        "variables[0].sensors[1].validity; if one signal serves several lanes, say so in each"
    )
    assert any(e.startswith(validity) for e in found), found
    # a value read as a validity is never a sharing
    data = bench_dict()
    data["variables"][0]["sensors"][1].update(validity="AOA_2_Value")
    both = "variables[0].sensors[1].validity: signal AOA_2_Data.AOA_2_Value is also "
    assert f"{both}variables[0].sensors[1].value" in errors(tmp_path, data)


def test_shared_by_one_lane_only_is_a_warning(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][0]["sensors"][0]["validity"] = {"signal": "AOA_1_Valid", "shared": True}
    report = report_for(tmp_path, data)
    assert report.errors == []
    assert [str(w) for w in report.warnings] == [
        "variables[0].sensors[0].validity: shared: true, but no other lane of this variable "
        "reads AOA_1_Data.AOA_1_Valid"
    ]


def test_polarity_against_the_value_table(tmp_path: Path) -> None:
    data = _fixture("tesla_model3_party")
    data["variables"][0]["sensors"][0]["valid_values"] = [0]
    (w,) = report_for(tmp_path, data).warnings
    assert str(w) == (
        "variables[0].sensors[0].validity.signal: valid_values [0] counts 0 "
        "('ONE_OR_MORE_WSS_INVALID') as valid in signal ESP_wheelSpeedsQF's value table: "
        "valid_values lists the raw values that mean valid; is the polarity right?"
    )


def test_missing_own_messages_say_how_to_generate_them(tmp_path: Path) -> None:
    data = _fixture("vw_mqb")
    data["dbc"] = data["dbc"][:1]
    found = errors(tmp_path, data)
    want = (
        f"variables[0].output.message: message 'WHEEL_SPEED_Vote' is not in vw_mqb.dbc; "
        f"quadvote dbc -c {tmp_path / 'gw.yaml'} -o FILE.dbc writes it, then add FILE.dbc to dbc"
    )
    assert want in found
    assert sum("'QV_Reset' is not in" in e for e in found) == 1  # inherited: reported once


def test_two_dbc_files_defining_one_message(tmp_path: Path) -> None:
    data = _fixture("vw_mqb")
    data["dbc"].append(str(FIXTURES / "tesla_model3_party_quadvote.dbc"))
    cfg = load_config(write_config(tmp_path, data))
    with pytest.raises(DbcError) as info:
        load_config_dbc(cfg)
    assert str(info.value) == (
        f"{FIXTURES / 'tesla_model3_party_quadvote.dbc'}: message WHEEL_SPEED_Vote is also "
        f"defined in {FIXTURES / 'vw_mqb_quadvote.dbc'}"
    )
    renamed = tmp_path / "other.dbc"
    renamed.write_text(
        (FIXTURES / "abs_quadvote.dbc").read_text().replace("WHEEL_SPEED_Vote", "OTHER_Vote")
        .replace("QV_Reset", "OTHER_Reset").replace("QV_Status", "OTHER_Status")
    )  # fmt: skip
    data["dbc"][-1] = str(renamed)
    cfg = load_config(write_config(tmp_path, data))
    with pytest.raises(DbcError, match=r"other\.dbc: message OTHER_Vote has frame id 0x300, as has "
                       r"message WHEEL_SPEED_Vote in .*vw_mqb_quadvote\.dbc$"):  # fmt: skip
        load_config_dbc(cfg)


def test_lenient_loading_still_refuses_an_output_strict_mode_objects_to(tmp_path: Path) -> None:
    data = _fixture("vw_mqb")
    data["variables"][0]["output"] = {"message": "PLA_01", "voted": "PLA_LW_Soll", "quality":
                                      "PLA_Status_PLA_ESP", "valid": ["COUNTER"] * 4}  # fmt: skip
    found = errors(tmp_path, data)
    assert found[0] == (
        "variables[0].output.message: message 'PLA_01' is sent by quadvote, but The signals "
        "PLA_Bremsverzoegerung and PLA_Bremsmoment are overlapping in message PLA_01 (only "
        "input messages may be loaded leniently)"
    )


def test_dbc_strict_false_where_strict_loads_is_a_warning(tmp_path: Path) -> None:
    data = bench_dict()
    data["dbc_strict"] = False
    assert [str(w) for w in report_for(tmp_path, data).warnings] == [
        "dbc_strict: false, but quadvote.dbc load strictly as well: leave dbc_strict out"
    ]


def test_frame_id_must_match_the_dbc(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][1]["output"]["frame_id"] = 0x310
    assert errors(tmp_path, data) == [
        "variables[1].output.frame_id: message PITCH_RATE_Vote is 0x301 in the DBC, not 0x310 "
        "(regenerate it with quadvote dbc, or correct frame_id)"
    ]


def test_a_multiplexed_output_is_refused(tmp_path: Path) -> None:
    data = _fixture("multiplex_2")
    data["variables"][0]["output"] = {"message": "Normal", "voted": "S2", "quality": "S1",
                                      "valid": ["S0"] * 4}  # fmt: skip
    assert errors(tmp_path, data)[0] == (
        "variables[0].output.message: message 'Normal' is multiplexed: quadvote sends plain "
        "messages only"
    )
