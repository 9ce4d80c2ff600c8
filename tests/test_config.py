"""The gateway config: every bad key gives a one-line error that names it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from kit import BENCH16_YAML, BENCH_YAML, bench_dict, write_config

from gateway.errors import ConfigError, ParamsError
from gateway.files.config import GatewayConfig, default_config, load_config


def load(tmp_path: Path, data: dict) -> GatewayConfig:
    return load_config(write_config(tmp_path, data))


def fails(tmp_path: Path, data: dict, pattern: str, error: type = ConfigError) -> str:
    with pytest.raises(error) as info:
        load(tmp_path, data)
    msg = str(info.value)
    assert "\n" not in msg
    assert re.search(pattern, msg), msg
    return msg


def test_bench_config_loads() -> None:
    cfg = load_config(BENCH_YAML)
    assert [v.name for v in cfg.variables] == ["AOA", "PITCH_RATE", "AIRSPEED"]
    assert (cfg.bus.interface, cfg.bus.channel, cfg.bus.fd) == ("socketcan", "vcan0", False)
    assert cfg.rate_hz == 100 and cfg.mode == "timer"
    assert cfg.dbc_files == (BENCH_YAML.parent / "../dbc/quadvote.dbc",)
    assert cfg.dbc_files[0].is_file() and cfg.dbc_strict
    assert cfg.record == BENCH_YAML.parent.resolve() / "bench.db"
    aoa = cfg.variables[0]
    assert aoa.sensors[2].value == "AOA_3_Value" and aoa.sensors[2].timeout_s == 0.03
    assert [r.signal for r in aoa.reset] == ["QV_ResetAll", "QV_Reset_AOA"]
    names = {(s.role, s.lane): s.name for s in aoa.output.signals}
    assert names["voted", None] == "AOA_Voted" and names["valid", 3] == "AOA_Valid4"
    assert aoa.params.range.upper == 45.0
    assert cfg.bus.resume_s == 0.5  # the default bound on resuming after an outage


def test_config_is_frozen() -> None:
    cfg = load_config(BENCH_YAML)
    with pytest.raises(AttributeError):
        cfg.rate_hz = 50  # type: ignore[misc]
    with pytest.raises(TypeError):
        cfg.bus.options["x"] = 1  # type: ignore[index]


def test_default_and_bench16_configs() -> None:
    demo = default_config()
    assert demo.bus.interface == "virtual" and demo.dbc_files[0].is_file()
    assert demo.variables[0].params.range.upper == 10.0  # the paper's section 4
    assert len(load_config(BENCH16_YAML).variables) == 16


def test_defaults_when_keys_left_out(tmp_path: Path) -> None:
    data = bench_dict()
    for key in ("bus", "mode", "realtime", "record", "status", "reset"):
        data.pop(key, None)
    for var in data["variables"]:
        var.pop("timeout_s")
        var.pop("reset")
        var.pop("output")
    cfg = load(tmp_path, data)
    assert (cfg.bus.interface, cfg.bus.channel) == ("socketcan", "vcan0")
    assert cfg.status is None and cfg.reset == () and cfg.record is None
    assert cfg.status_every == 1 and cfg.late_threshold_s is None
    assert cfg.realtime.cpu_dma_latency_us is None and cfg.realtime.freeze_gc is True
    assert cfg.variables[0].sensors[0].timeout_s == pytest.approx(0.03)
    assert cfg.variables[1].output.message == "PITCH_RATE_Vote"


def test_top_reset_is_inherited_unless_overridden(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][0].pop("reset")
    data["variables"][1]["reset"] = None
    cfg = load(tmp_path, data)
    assert [r.signal for r in cfg.variables[0].reset] == ["QV_ResetAll"]
    assert cfg.variables[1].reset == ()


def test_inline_params(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][0]["params"] = yaml.safe_load(
        (BENCH_YAML.parent / "params" / "aoa.yaml").read_text()
    )
    cfg = load(tmp_path, data)
    assert cfg.variables[0].params.range.lower == -30.0
    assert "variables[0].params" in cfg.variables[0].params_source


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda d: d.pop("dbc"), r"gw\.yaml: dbc: missing key"),
        (lambda d: d.pop("rate_hz"), r"rate_hz: missing key"),
        (lambda d: d.pop("variables"), r"variables: missing key"),
        (lambda d: d.update(colour="red"), r"colour: unknown key"),
        (lambda d: d.update(rate_hz="fast"), r"rate_hz: must be a number \(got 'fast'\)"),
        (lambda d: d.update(rate_hz=0), r"rate_hz: must be greater than 0"),
        (lambda d: d.update(mode="poll"), r"mode: must be one of timer, frame"),
        (lambda d: d.update(variables=[]), r"variables: must list at least one"),
        (lambda d: d["bus"].update(fd="yes"), r"bus\.fd: must be true or false"),
        (lambda d: d["bus"].update(chanel="vcan1"), r"bus\.chanel: unknown key"),
        (lambda d: d["bus"].update(channel=None), r"bus\.channel: must be a channel"),
        (lambda d: d["bus"].update(bitrate=-5), r"bus\.bitrate: must be at least 1"),
        (lambda d: d["bus"].update(options={"channel": "x"}), r"bus\.options\.channel: set it"),
        (lambda d: d["bus"].update(resume_s=0), r"bus\.resume_s: must be greater than 0"),
        (lambda d: d["bus"].update(resume_s=61), r"bus\.resume_s: must be at most 60"),
        (lambda d: d["bus"].update(resume_s="fast"), r"bus\.resume_s: must be a number"),
        (lambda d: d["bus"].update(options={"resume_s": 1}), r"bus\.options\.resume_s: set it"),
        (lambda d: d["realtime"].update(priority=100), r"realtime\.priority: must be at most 99"),
        (lambda d: d["realtime"].update(cpus=[1, 1]), r"realtime\.cpus: lists a CPU twice"),
        (lambda d: d["realtime"].update(cpus=["a"]), r"realtime\.cpus: must be a list"),
        (
            lambda d: d["realtime"].update(cpu_dma_latency_us=-1),
            r"realtime\.cpu_dma_latency_us: must be at least 0",
        ),
        (
            lambda d: d["realtime"].update(cpu_dma_latency_us="0"),
            r"realtime\.cpu_dma_latency_us: must be a whole number",
        ),
        (lambda d: d["realtime"].update(freeze_gc="yes"), r"realtime\.freeze_gc: must be true"),
        (lambda d: d.update(status_every=-1), r"status_every: must be at least 0"),
        (lambda d: d.update(status_every=1.5), r"status_every: must be a whole number"),
        (lambda d: d.update(late_threshold_s=0), r"late_threshold_s: must be greater than 0"),
        (lambda d: d.update(late_threshold_s=0.01), r"late_threshold_s: must be less than 0\.01"),
        (lambda d: d.update(status={"message": "QV Status"}), r"status\.message: must be a name"),
        (lambda d: d.update(reset={"message": "QV_Reset"}), r"reset\.signal: missing key"),
        (lambda d: d["variables"][1].pop("name"), r"variables\[1\]\.name: missing key"),
        (lambda d: d["variables"][1].update(nmae="x"), r"variables\[1\]\.nmae: unknown key"),
        (
            lambda d: d["variables"][1]["sensors"].pop(),
            r"variables\[1\]\.sensors: must list exactly 4 sensors \(got 3\)",
        ),
        (
            lambda d: d["variables"][1]["sensors"][2].pop("value"),
            r"variables\[1\]\.sensors\[2\]\.value: missing key",
        ),
        (
            lambda d: d["variables"][1]["sensors"][2].update(validity=7),
            r"variables\[1\]\.sensors\[2\]\.validity: must be a signal of the value's message, "
            r"a \{message, signal\} mapping, or null \(got 7\)",
        ),
        (
            lambda d: d["variables"][1]["sensors"][2].update(validity={"signal": "V", "x": 1}),
            r"variables\[1\]\.sensors\[2\]\.validity\.x: unknown key",
        ),
        (
            lambda d: d["variables"][1]["sensors"][2].update(validity={"message": "M"}),
            r"variables\[1\]\.sensors\[2\]\.validity\.signal: missing key",
        ),
        (
            lambda d: d["variables"][1]["sensors"][2].update(
                validity={"signal": "V", "shared": "yes"}
            ),
            r"variables\[1\]\.sensors\[2\]\.validity\.shared: must be true or false",
        ),
        (
            lambda d: d["variables"][1]["sensors"][2].update(validity=None, valid_values=[0]),
            r"variables\[1\]\.sensors\[2\]\.valid_values: needs a validity signal \(validity "
            r"is null: the lane is valid whenever its value is fresh\)$",
        ),
        (lambda d: d.update(dbc=[]), r"dbc: must list at least one DBC file"),
        (lambda d: d.update(dbc=["a.dbc", 3]), r"dbc\[1\]: must be a DBC file name \(got 3\)$"),
        (lambda d: d.update(dbc=7), r"dbc: must be a DBC file name, or a list of them \(got 7\)$"),
        (
            lambda d: d.update(dbc=["a.dbc", "./a.dbc"]),
            r"dbc\[1\]: names the same file as dbc\[0\]",
        ),
        (lambda d: d.update(dbc_strict="no"), r"dbc_strict: must be true or false"),
        (
            lambda d: d["variables"][0]["output"].update(frame_id=0x20000000),
            r"variables\[0\]\.output\.frame_id: must be at most 536870911",
        ),
        (lambda d: d.update(status={"message": "S", "frame_id": -1}), r"status\.frame_id: must"),
        (
            lambda d: d["variables"][2].update(name="AOA"),
            r"variables\[2\]\.name: duplicate variable name",
        ),
        (
            lambda d: d["variables"][0].update(timeout_s=0.001),
            r"variables\[0\]\.timeout_s: must be at least one cycle \(0\.01 s",
        ),
        (
            lambda d: d["variables"][0]["output"].update(valid=["a", "b"]),
            r"variables\[0\]\.output\.valid: must list 4 signal names",
        ),
        (
            lambda d: d["variables"][0]["output"].update(voted=None),
            r"variables\[0\]\.output\.voted: is required",
        ),
        (
            lambda d: d["variables"][0]["output"].update(colour="AOA_Voted"),
            r"variables\[0\]\.output\.colour: unknown key",
        ),
        (
            lambda d: d["variables"][0].update(params=3),
            r"variables\[0\]\.params: must be a parameter file name or a mapping",
        ),
        (
            lambda d: d["variables"][0].update(reset=[]),
            r"variables\[0\]\.reset: must list at least one",
        ),
    ],
)
def test_bad_keys_are_named(tmp_path: Path, edit, pattern: str) -> None:
    data = bench_dict()
    edit(data)
    fails(tmp_path, data, pattern)


def test_dbc_list_and_validity_forms(tmp_path: Path) -> None:
    data = bench_dict()
    data["dbc"] = [data["dbc"], "outputs.dbc"]
    data["dbc_strict"] = False
    lanes = data["variables"][0]["sensors"]
    # (a Reset source's message may not carry a validity: another message here)
    lanes[1]["validity"] = {"message": "AIRSPEED_1_Data", "signal": "AIRSPEED_1_Valid"}
    lanes[2]["validity"] = None
    del lanes[3]["validity"]
    lanes[0]["validity"] = {"signal": "AOA_1_Valid", "shared": True}
    data["variables"][0]["output"]["frame_id"] = 0x18FF0001
    cfg = load(tmp_path, data)
    assert cfg.dbc_files[1] == tmp_path.resolve() / "outputs.dbc" and not cfg.dbc_strict
    s = cfg.variables[0].sensors
    assert [x.form for x in s] == ["mapping", "mapping", "none", "none"]
    assert s[0].validity is not None and s[0].validity.message == "AOA_1_Data"
    assert s[0].validity.shared and s[0].validity.key == "variables[0].sensors[0].validity"
    assert s[1].validity is not None and (s[1].validity.message, s[1].validity.shared) == (
        "AIRSPEED_1_Data",
        False,
    )
    assert cfg.variables[1].sensors[0].form == "signal"
    assert cfg.variables[0].output.frame_id == 0x18FF0001


def test_params_rate_must_match(tmp_path: Path) -> None:
    data = bench_dict()
    data["rate_hz"] = 50
    msg = fails(tmp_path, data, r"variables\[0\]\.params: rate_hz 100 of the voter parameters")
    assert "must equal the config's rate_hz 50" in msg


def test_bad_inline_params_name_the_key(tmp_path: Path) -> None:
    data = bench_dict()
    params = yaml.safe_load((BENCH_YAML.parent / "params" / "aoa.yaml").read_text())
    params["range"]["upper"] = "ten"
    data["variables"][0]["params"] = params
    fails(tmp_path, data, r"variables\[0\]\.params: range\.upper: must be a number", ParamsError)


def test_missing_params_file(tmp_path: Path) -> None:
    data = bench_dict()
    data["variables"][0]["params"] = "nope.yaml"
    fails(tmp_path, data, r"nope\.yaml: cannot read", ParamsError)


def test_relative_paths_follow_the_config_file(tmp_path: Path) -> None:
    data = bench_dict()
    data["dbc"] = "db/x.dbc"
    data["record"] = "rec.db"
    sub = tmp_path / "cfg"
    sub.mkdir()
    cfg = load_config(write_config(sub, data))
    assert cfg.dbc_files == (sub.resolve() / "db" / "x.dbc",)
    assert cfg.record == sub.resolve() / "rec.db"


def test_not_a_mapping_and_bad_yaml(tmp_path: Path) -> None:
    p = tmp_path / "a.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match=r"a\.yaml: \(top level\): must be a mapping"):
        load_config(p)
    p.write_text("dbc: [\n")
    with pytest.raises(ConfigError, match=r"a\.yaml:\d+: invalid YAML"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


def test_with_bus_override() -> None:
    cfg = load_config(BENCH_YAML).with_bus(interface="virtual", channel="x")
    assert cfg.bus.interface == "virtual" and cfg.bus.channel == "x"


def test_loop_keys_reach_the_loop_settings(tmp_path: Path) -> None:
    from gateway.core.stepper import LoopSettings

    data = bench_dict()
    data.update(status_every=10, late_threshold_s=0.002, mode="frame")
    data["realtime"].update(cpu_dma_latency_us=0, freeze_gc=False)
    cfg = load(tmp_path, data)
    assert cfg.realtime.cpu_dma_latency_us == 0
    settings = LoopSettings.from_config(cfg)
    assert (settings.status_divisor, settings.late_s, settings.mode) == (10, 0.002, "frame")
    assert settings.freeze_gc is False
    assert LoopSettings.from_config(load_config(BENCH_YAML)).late_s == pytest.approx(0.001)
