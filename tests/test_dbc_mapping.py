"""Public DBCs as their authors wrote them (tests/fixtures/dbc/README.md): each layout mapped
by a config, checked, and voted through the built gateway's Pipeline over python-can's
virtual bus.

Each run sends the sensors' frames on a virtual channel, feeds what the gateway's
bus receives into the Pipeline on virtual time (one step per cycle, no wall clock),
sends the output frames and decodes them on a third bus with the generated DBC: the
four lanes are voted with the validities the layout gives them.
"""

from __future__ import annotations

import itertools
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
import yaml
from kit import ROOT, write_config

from gateway.canbus.check import check, describe_lanes
from gateway.canbus.codec import InputEncoder
from gateway.canbus.dbc import load_config_dbc, load_dbc
from gateway.cli import main
from gateway.daemon.builder import build
from gateway.errors import DbcError
from gateway.files.config import load_config

FIXTURES = ROOT / "tests" / "fixtures" / "dbc"
LAYOUTS = ("vw_mqb", "tesla_model3_party", "abs", "multiplex_2")
_channels = itertools.count()

#: a sender of raw payloads: (message name, signal values) -> frames
Extra = Callable[[int], list[tuple[str, dict[str, float]]]]


def fixture_dict(name: str) -> dict[str, Any]:
    """A fixture config with its relative paths made absolute (to write it elsewhere)."""
    data = yaml.safe_load((FIXTURES / f"{name}.yaml").read_text())
    data["dbc"] = [str(FIXTURES / p) for p in data["dbc"]]
    for var in data["variables"]:
        var["params"] = str(FIXTURES / var["params"])
    return data


class Bench:
    """Sensors, the gateway's bus and a listener on one virtual channel, the Pipeline on a
    virtual clock."""

    def __init__(self, config: Any) -> None:
        self.config = config
        gw = build(config)  # the one builder: every DBC file loaded, the config checked
        self.db, self.pipeline = gw.db, gw.pipeline
        self.encoder = InputEncoder(config, self.db)
        channel = f"qv-mapping-{next(_channels)}"
        self.buses = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
        self.sensors, self.gateway, self.listener = self.buses
        self.out = {
            self.db.get_message_by_name(v.output.message).frame_id: v.name for v in config.variables
        }
        self.k = 0
        self.events: list[Any] = []  # the fault events of every step

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()

    def send(self, name: str, values: dict[str, float]) -> None:
        """One frame of message ``name``: the signals given, the others 0 (raw)."""
        msg = self.db.get_message_by_name(name)
        data = {s.name: 0 for s in msg.signals}
        data.update(values)
        self.sensors.send(
            can.Message(
                arbitration_id=msg.frame_id,
                is_extended_id=msg.is_extended_frame,
                data=msg.encode(data, scaling=True, strict=False),
            )
        )

    def cycle(self, frames: list[can.Message]) -> dict[str, Any]:
        """Send ``frames``, drain them into the Pipeline, step at the next cycle's time and
        return the decoded output frame of the first variable."""
        t = self.k * self.config.period_s
        self.k += 1
        for f in frames:
            self.sensors.send(f)
        while (m := self.gateway.recv(0)) is not None:
            self.pipeline.feed(m, t)
        res = self.pipeline.step(t)
        self.events += res.events
        for f in res.frames:
            self.gateway.send(f)
        decoded: dict[str, Any] = {}
        while (m := self.listener.recv(0)) is not None:
            if m.arbitration_id in self.out:
                decoded = self.db.decode_message(m.arbitration_id, m.data, decode_choices=False)
        return decoded

    def run(self, n: int, frames: Callable[[int], list[can.Message]]) -> list[dict[str, Any]]:
        return [self.cycle(frames(k)) for k in range(n)]


@pytest.fixture()
def bench_of() -> Iterator[Callable[[Any], Bench]]:
    made: list[Bench] = []

    def make(config: Any) -> Bench:
        made.append(Bench(config))
        return made[-1]

    yield make
    for b in made:
        b.close()


def valid_bits(out: dict[str, Any], prefix: str) -> list[int]:
    return [int(out[f"{prefix}_Valid{i}"]) for i in (1, 2, 3, 4)]


# ------------------------------------------------------------------------------ checks


@pytest.mark.parametrize("name", LAYOUTS)
def test_each_layout_checks_clean(name: str) -> None:
    cfg = load_config(FIXTURES / f"{name}.yaml")
    report = check(cfg, load_config_dbc(cfg))
    assert report.errors == []
    want = ["dbc_strict"] if name == "vw_mqb" else []
    assert [w.key for w in report.warnings] == want, report.warnings


def test_vw_mqb_loads_only_leniently_and_says_why() -> None:
    with pytest.raises(DbcError) as info:
        load_dbc(FIXTURES / "vw_mqb.dbc")
    msg = str(info.value)
    assert (
        "signals PLA_Bremsverzoegerung and PLA_Bremsmoment are overlapping in message PLA_01" in msg
    )
    assert "dbc_strict: false loads it as cantools' non-strict mode does" in msg
    cfg = load_config(FIXTURES / "vw_mqb.yaml")
    (warning,) = check(cfg, load_config_dbc(cfg)).warnings
    assert str(warning) == (
        "dbc_strict: false: loaded as cantools' non-strict mode does; strict mode objects to "
        "1 message(s): PLA_01: The signals PLA_Bremsverzoegerung and PLA_Bremsmoment are "
        "overlapping in message PLA_01"
    )


def test_verbose_reports_the_validity_form_of_every_lane(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["check-config", "--verbose", str(FIXTURES / "tesla_model3_party.yaml")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith(
        "WHEEL_SPEED lane 1: value ESP_wheelSpeedFrL in ESP_wheelSpeeds (0x175); validity "
        "ESP_wheelSpeedsQF in ESP_B (0x155) (form: mapping, its own message: 0 when older than "
        "0.1 s, shared with lanes 2, 3 and 4), valid when 1"
    )
    assert out[-1].endswith(
        "2 input frames, status QV_Status (0x302), virtual qv-tesla, 50 Hz timer mode"
    )
    cfg = load_config(FIXTURES / "multiplex_2.yaml")
    lines = describe_lanes(cfg, load_config_dbc(cfg))
    assert lines[0] == (
        "COUNTS lane 1: value S3 in Extended (0x0C00FEFEx) when S0 = 0 and S1 = 0; validity S2 "
        "of the same message when S0 = 0 and S1 = 0 (form: signal), valid when 0"
    )
    assert lines[1].endswith(
        "when S0 = 0 and S1 = 2; no validity signal (form: none): valid whenever the value is "
        "fresh (newer than 0.05 s)"
    )
    assert (
        "validity S8 of the same message when S6 = 2 (form: signal, other frames than the "
        in lines[3]
    )


# ------------------------------------------------------------------------------ runs


def test_vw_mqb_qbits_in_another_message_where_1_means_bad(bench_of) -> None:
    b = bench_of(load_config(FIXTURES / "vw_mqb.yaml"))
    speeds = [50.0, 50.5, 49.5, 50.2]

    def frames(k: int, qbits=(0, 0, 0, 0), send_qbits: bool = True) -> list[can.Message]:
        f = b.encoder.encode("WHEEL_SPEED", speeds)
        out = [f[0]]  # ESP_19: the speeds
        if send_qbits:
            b.send(
                "ESP_10",
                {f"ESP_QBit_Wegimpuls_{w}": q for w, q in zip(("VL", "VR", "HL", "HR"), qbits)},
            )
        return out

    outs = b.run(60, frames)
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [1, 1, 1, 1]
    assert outs[-1]["WHEEL_SPEED_Quality"] == 4
    assert outs[-1]["WHEEL_SPEED_Voted"] == pytest.approx(50.1, abs=0.26)
    # the rear right QBit reads 1 (bad): that lane's input validity is 0, the flagged
    # window (8 of 10) declares it, and the other three vote on
    outs = [b.cycle(frames(k, qbits=(0, 0, 0, 1))) for k in range(10)]
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [1, 1, 1, 0]
    assert outs[-1]["WHEEL_SPEED_Flagged4"] == 1 and outs[-1]["WHEEL_SPEED_Quality"] == 3
    # ESP_10 stops: the quality bits age out (0.1 s), every lane's validity with them,
    # though the speeds keep coming
    outs = [b.cycle(frames(k, send_qbits=False)) for k in range(15)]
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [0, 0, 0, 0]
    assert outs[-1]["WHEEL_SPEED_Quality"] == 0
    assert b.pipeline.stats.timeouts > 0


def test_vw_mqb_speeds_without_validity_are_valid_while_fresh(bench_of, tmp_path: Path) -> None:
    data = fixture_dict("vw_mqb")
    for s in data["variables"][0]["sensors"]:
        del s["validity"], s["valid_values"]
    cfg = load_config(write_config(tmp_path, data))
    assert [s.form for s in cfg.variables[0].sensors] == ["none"] * 4
    b = bench_of(cfg)
    outs = b.run(60, lambda k: b.encoder.encode(0, [50.0, 50.5, 49.5, 50.2]))
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [1, 1, 1, 1]
    # ESP_19 stops: a timed-out lane has validity 0, so the flagged window still sees it
    outs = [b.cycle([]) for _ in range(15)]
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [0, 0, 0, 0]
    assert outs[-1]["WHEEL_SPEED_Flagged1"] == 1
    with pytest.raises(Exception, match="has no validity signal, so it can only be sent as valid"):
        b.encoder.encode(0, [50.0] * 4, [True, False, True, True])


def test_tesla_one_flag_for_four_speeds(bench_of) -> None:
    b = bench_of(load_config(FIXTURES / "tesla_model3_party.yaml"))
    speeds = [80.0, 80.4, 79.6, 80.2]
    assert b.encoder.frame_lanes(0) == [(0, 1, 2, 3), (0, 1, 2, 3)]  # ESP_wheelSpeeds, ESP_B
    outs = b.run(60, lambda k: b.encoder.encode(0, speeds))
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [1, 1, 1, 1]
    assert outs[-1]["WHEEL_SPEED_Voted"] == pytest.approx(80.1, abs=0.3)
    # ESP_wheelSpeedsQF = 0 (ONE_OR_MORE_WSS_INVALID): all four lanes lose their validity
    outs = [b.cycle(b.encoder.encode(0, speeds, [False] * 4)) for _ in range(10)]
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [0, 0, 0, 0]
    with pytest.raises(Exception, match="lanes 1 and 2 share validity signal ESP_wheelSpeedsQF"):
        b.encoder.encode(0, speeds, [True, False, True, True])


def reacquiring(tmp_path: Path, name: str, enabled: bool) -> dict[str, Any]:
    """The fixture config ``name`` with its voter parameters inline, re-acquisition
    (R-D-21) switched on or off."""
    data = fixture_dict(name)
    var = data["variables"][0]
    params = yaml.safe_load(Path(var["params"]).read_text())
    params["reacquisition"] = {"enabled": enabled}
    var["params"] = params
    return data


def braking(k: int) -> list[float]:
    """Four wheel speeds in km/h, braking from 50 at 5 km/h per second (50 Hz cycles)."""
    v = 50.0 - 0.1 * k
    return [v, v + 0.5, v - 0.5, v + 0.2]


@pytest.mark.req("R-D-21")
@pytest.mark.parametrize("enabled", [True, False])
def test_vw_mqb_four_second_dropout_of_the_speeds_frame(
    bench_of, tmp_path: Path, enabled: bool
) -> None:
    """ESP_19, the one frame with all four wheel speeds, is lost for 4 s while the car
    brakes from 50 to 30 km/h. With re-acquisition the speeds are voted again at once
    (quality 4, as at power-on); without it, all four lanes miscompare against the vote
    frozen at 50 km/h and the variable stays at quality 0 (what issue 21 found)."""
    data = reacquiring(tmp_path, "vw_mqb", enabled)
    for s in data["variables"][0]["sensors"]:
        del s["validity"], s["valid_values"]  # valid while fresh: a lost frame times out
    b = bench_of(load_config(write_config(tmp_path, data)))
    outs = b.run(50, lambda k: b.encoder.encode(0, braking(0)))
    assert outs[-1]["WHEEL_SPEED_Quality"] == 4
    outs = [b.cycle([]) for _ in range(200)]  # 4 s without ESP_19
    assert outs[-1]["WHEEL_SPEED_Quality"] == 0
    assert outs[-1]["WHEEL_SPEED_Voted"] == pytest.approx(50.1, abs=0.02), "frozen (2.5)"
    outs = [b.cycle(b.encoder.encode(0, braking(200))) for _ in range(500)]  # 10 s more
    restarts = [(e.kind, e.state) for e in b.events if e.kind == "reacquired"]
    if enabled:
        assert outs[0]["WHEEL_SPEED_Quality"] == 4, "the first cycle back votes all four"
        assert outs[0]["WHEEL_SPEED_Voted"] == pytest.approx(30.1, abs=0.02)
        assert all(o["WHEEL_SPEED_Quality"] == 4 for o in outs)
        assert restarts == [("reacquired", "restarted")]
    else:
        assert all(o["WHEEL_SPEED_Quality"] == 0 for o in outs[-400:])
        last = outs[-1]
        assert [last[f"WHEEL_SPEED_Miscompare{i}"] for i in (1, 2, 3, 4)] == [1, 1, 1, 1]
        assert last["WHEEL_SPEED_Voted"] == pytest.approx(50.1, abs=0.02)
        assert restarts == []


@pytest.mark.req("R-D-21")
@pytest.mark.parametrize("enabled", [True, False])
def test_tesla_six_seconds_of_the_shared_invalid_flag(
    bench_of, tmp_path: Path, enabled: bool
) -> None:
    """ESP_wheelSpeedsQF reads ONE_OR_MORE_WSS_INVALID for 6 s while the speeds keep
    coming and fall from 50 to 20 km/h: the four lanes' input validity is 0 throughout.
    Re-acquisition votes them again as soon as the flag reads valid; without it they
    stay failed by miscompare, quality 0 to the end."""
    cfg = load_config(write_config(tmp_path, reacquiring(tmp_path, "tesla_model3_party", enabled)))
    b = bench_of(cfg)
    outs = b.run(50, lambda k: b.encoder.encode(0, braking(0)))
    assert outs[-1]["WHEEL_SPEED_Quality"] == 4
    outs = [b.cycle(b.encoder.encode(0, braking(k), [False] * 4)) for k in range(300)]
    assert outs[-1]["WHEEL_SPEED_Quality"] == 0
    outs = [b.cycle(b.encoder.encode(0, braking(300))) for _ in range(500)]
    restarts = [e for e in b.events if e.kind == "reacquired"]
    if enabled:
        assert outs[0]["WHEEL_SPEED_Quality"] == 4
        assert outs[-1]["WHEEL_SPEED_Voted"] == pytest.approx(20.1, abs=0.05)
        assert all(o["WHEEL_SPEED_Quality"] == 4 for o in outs)
        assert [(e.variable, e.signal, e.state) for e in restarts] == [
            ("WHEEL_SPEED", None, "restarted")
        ]
    else:
        assert all(o["WHEEL_SPEED_Quality"] == 0 for o in outs[-400:])
        last = outs[-1]
        assert [last[f"WHEEL_SPEED_Miscompare{i}"] for i in (1, 2, 3, 4)] == [1, 1, 1, 1]
        assert restarts == []


def test_abs_quality_bit_matrix_in_another_message(bench_of) -> None:
    b = bench_of(load_config(FIXTURES / "abs.yaml"))
    speeds = [20.0, 20.1, 19.9, 20.05]
    quality = {"FL": 0, "FR": 0, "RL": 0, "RR": 0}

    def frames(k: int) -> list[can.Message]:
        b.send("BREMSE_32", {f"WheelQuality_{w}": q for w, q in quality.items()})
        return [b.encoder.encode(0, speeds)[0]]  # BREMSE_33

    outs = b.run(40, frames)
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [1, 1, 1, 1]
    quality.update(FL=1, FR=2)  # reduced monitoring, reduced accuracy: still valid
    outs = b.run(20, frames)
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [1, 1, 1, 1]
    quality.update(RR=64)  # invalid generic
    outs = b.run(10, frames)
    assert valid_bits(outs[-1], "WHEEL_SPEED") == [1, 1, 1, 0]
    assert outs[-1]["WHEEL_SPEED_Quality"] == 3


def test_multiplexed_lanes_are_taken_when_their_page_is_selected(bench_of) -> None:
    b = bench_of(load_config(FIXTURES / "multiplex_2.yaml"))
    values = [100.0, 101.0, 99.0, 102.0]
    # three frames carry the four lanes: S0=0,S1=0 with S6=1 (S3, S2 and S7); S0=0,S1=2
    # with S6=2 (S4 and S8); S0=1 with S6=1 (S5 and S7 again)
    assert b.encoder.frame_lanes(0) == [(0, 3), (1, 3), (2, 3)]
    outs = b.run(40, lambda k: b.encoder.encode(0, values))
    assert valid_bits(outs[-1], "COUNTS") == [1, 1, 1, 1]
    assert b.pipeline.values[0].tolist() == values
    assert outs[-1]["COUNTS_Voted"] == pytest.approx(100.5, abs=0.5)
    # the frames with S6 = 2 stop: lane 4's validity S8 ages out though its value S7 keeps
    # coming, and lane 2's S4 (no validity signal) times out with them
    outs = [
        b.cycle([f for i, f in enumerate(b.encoder.encode(0, values)) if i != 1]) for _ in range(12)
    ]
    assert valid_bits(outs[-1], "COUNTS") == [1, 0, 1, 0]
    assert b.pipeline.t_last[0, 3] > b.pipeline.t_valid[0, 3]


# ------------------------------------------------------------------------------ generator


@pytest.mark.parametrize("name", LAYOUTS)
def test_committed_output_dbcs_equal_the_generator(name: str, tmp_path: Path) -> None:
    """quadvote dbc regenerates each *_quadvote.dbc exactly (from a copy of the fixtures)."""
    work = tmp_path / "fixtures"
    shutil.copytree(FIXTURES, work)
    out = work / f"{name}_quadvote.dbc"
    assert main(["dbc", "-c", str(work / f"{name}.yaml"), "-o", str(out)]) == 0
    assert out.read_bytes() == (FIXTURES / out.name).read_bytes(), f"run quadvote dbc for {name}"
    cantools.database.load_file(str(out), strict=True)
