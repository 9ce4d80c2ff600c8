"""Two redundant buses: the config, freshest wins and dedupe, per-bus health, a lost bus.

The behaviour is tested on the stepping core in virtual time, the simulator's
dual-bus frames (each sensor frame on every bus it goes on, a bus cut, a babbling
node) fed to it as replay feeds them; the live loop on two python-can virtual
channels is in tests/test_dual_bus_live.py.
"""

from __future__ import annotations

import can
import numpy as np
import pytest
from kit.dual import dual_config, dual_dict, dual_scenario
from kit.paths import DATA

from gateway.canbus.codec import decode
from gateway.canbus.dbc import load_config_dbc
from gateway.core.stepper import Stepper
from gateway.daemon.builder import build
from gateway.errors import ConfigError
from gateway.files.config import parse_config
from gateway.files.config.buses import log_channel_map
from gateway.files.logs import read_logs
from gateway.tools.simulate import Simulation, write_simulation


def _run(config, scenario, until=None):
    gw = build(config)
    sim = Simulation(scenario, gw.config, gw.db)
    stepper = Stepper(gw.pipeline, gw.settings, sim.spec.start_s)
    end = sim.spec.start_s + sim.spec.duration_s if until is None else until
    steps = list(stepper.run(sim.frames(), until=end))
    return gw, stepper, steps


def _quality(steps):
    return np.array([int(s.result.output.quality[0]) for s in steps])


# -- config ---------------------------------------------------------------------------


def test_a_bus_list_names_each_bus_and_one_mapping_stays_one_bus() -> None:
    cfg = dual_config()
    assert cfg.bus_names == ("A", "B") and cfg.bus is cfg.buses[0]
    assert [b.log_channels for b in cfg.buses] == [("1", "a"), ("2", "b")]
    assert cfg.bus_status is not None and cfg.bus_status.message == "QV_BusStatus"
    one = parse_config({**dual_dict(), "bus": {"interface": "virtual", "channel": "x"}}, "t", DATA)
    assert (one.bus_names == ("bus",) and one.bus_status is None) or one.bus_status.explicit
    assert log_channel_map(one.buses) is None
    assert log_channel_map(cfg.buses) == {"1": "A", "a": "A", "2": "B", "b": "B"}


@pytest.mark.parametrize(
    ("change", "error"),
    [
        (lambda d: d["bus"].pop(), "bus: must list 2 to 8 buses"),
        (lambda d: d["bus"][1].update(name="A"), "bus[1]: name is also bus[0]'s"),
        (lambda d: d["bus"][1].update(channel="a"), "bus[1]: channel is also bus[0]'s"),
        (lambda d: d["bus"][1].update(log_channel=1), "bus[1]: log_channel '1' is also bus[0]'s"),
        (lambda d: d["bus"][0].pop("name"), "bus[0].name: missing key"),
        (lambda d: d["bus"][0].update(name="a b"), "bus[0].name: must be a short name"),
        (lambda d: d["bus"][0].update(fast=1), "bus[0].fast: unknown key"),
        (
            lambda d: d["variables"][0]["sensors"][1].update(buses=["C"]),
            "variables[0].sensors[1].buses: no bus named 'C' (buses: A, B)",
        ),
        (
            lambda d: d["variables"][0]["sensors"][1].update(buses=[]),
            "variables[0].sensors[1].buses: must be a bus name or a list",
        ),
        (
            lambda d: d["variables"][0]["output"].update(buses="Z"),
            "variables[0].output.buses: no bus named 'Z'",
        ),
        (
            lambda d: d.update(status=[{"message": "QV_Status", "buses": ["A", "A"]}]),
            "names a bus twice",
        ),
    ],
)
def test_check_config_says_what_is_wrong_with_the_buses_in_one_line(change, error) -> None:
    data = dual_dict()
    change(data)
    with pytest.raises(ConfigError) as caught:
        parse_config(data, "dual.yaml", DATA)
    text = str(caught.value)
    assert error in text and "\n" not in text, text


def test_sensors_sharing_a_message_must_name_the_same_buses() -> None:
    data = dual_dict()
    lane = data["variables"][0]["sensors"]
    lane[1]["validity"] = {"message": "AOA_1_Data", "signal": "AOA_1_Valid", "shared": True}
    lane[0]["buses"] = ["A"]
    with pytest.raises(ConfigError, match=r"sensors\[1\].buses: every bus, but .*sensors\[0\] "
                       r"reads AOA_1_Data too and names \['A'\]"):  # fmt: skip
        parse_config(data, "dual.yaml", DATA)


def test_a_channel_override_cannot_name_two_buses() -> None:
    with pytest.raises(ConfigError, match="a channel override names one bus, but bus lists 2"):
        dual_config().with_bus("virtual", "vcan9")
    assert {b.interface for b in dual_config().with_bus("socketcan").buses} == {"socketcan"}


# -- freshest wins, once --------------------------------------------------------------


def test_both_buses_carry_every_sensor_and_each_frame_counts_once() -> None:
    config = dual_config()
    gw, _stepper, steps = _run(config, dual_scenario(config, 2.0))
    red = gw.pipeline.redundancy
    a, b = red.counts
    assert a.frames == b.frames == 4 * 200  # every sensor frame on both buses
    # per frame, the first copy is the sample, the other bus's copy a duplicate
    assert a.accepted + b.accepted == 4 * 200 and a.duplicates + b.duplicates == 4 * 200
    assert gw.pipeline.stats.accepted == 4 * 200
    assert (_quality(steps) == 4).all()


def test_a_cut_bus_costs_no_cycle_and_no_quality_when_every_sensor_is_on_both() -> None:
    config = dual_config()
    scenario = dual_scenario(config, 3.0, {"A": {"cut": {"start_s": 1.0, "end_s": 2.0}}})
    gw, stepper, steps = _run(config, scenario)
    assert len(steps) == 300 and stepper.stats.missed_deadlines == 0
    assert (_quality(steps) == 4).all()
    a, b = gw.pipeline.redundancy.counts
    assert a.frames == 4 * 200 and b.frames == 4 * 300


@pytest.mark.req("R-2.5-4")
def test_lanes_split_across_buses_lose_two_lanes_with_a_cut_bus() -> None:
    """Lanes 1-2 only on A, 3-4 only on B, A cut from 1 s to 2 s: lanes 1 and 2 time out
    (input validity 0: a flagged fault once the window says so), so two valid signals
    remain: quality 2 (the number of valid signals voted), the vote the mean of lanes 3
    and 4; before the cut all four."""
    config = dual_config(split=True)
    scenario = dual_scenario(config, 3.0, {"A": {"cut": {"start_s": 1.0, "end_s": 2.0}}})
    gw, _, steps = _run(config, scenario)
    quality = _quality(steps)
    assert (quality[:100] == 4).all()
    timeout = round(config.variables[0].sensors[0].timeout_s * config.rate_hz)
    cut = quality[100 + timeout + 1 : 200]
    assert (cut == 2).all(), cut
    voted = np.array([float(s.result.output.voted[0]) for s in steps[150:200]])
    assert np.allclose(voted, (3.0 + 2.9) / 2)
    a, b = gw.pipeline.redundancy.counts
    assert a.refused == 0 and b.refused == 0  # each lane sent where it is accepted
    # frames of A's lanes arriving on B are refused there, not taken
    pipeline = gw.pipeline
    frame = next(m for m, _ in Simulation(scenario, gw.config, gw.db).frames())
    wrong = can.Message(
        arbitration_id=frame.arbitration_id, is_extended_id=False, data=frame.data, channel="B"
    )
    before = pipeline.stats.accepted
    pipeline.feed(wrong, 100.0)
    assert pipeline.stats.accepted == before and b.refused == 1


def test_a_copy_late_on_the_other_bus_never_rewinds_the_sample() -> None:
    """B carries every frame 0.4 periods after A: B's copy of a frame is a duplicate
    (the sample stays A's newest), so the vote is A's and counts are halved."""
    config = dual_config()
    scenario = dual_scenario(config, 1.0, {"B": {"delay_s": 0.004}})
    gw, _, steps = _run(config, scenario)
    a, b = gw.pipeline.redundancy.counts
    assert a.accepted == 400 and b.accepted == 0 and b.duplicates == 400
    assert (_quality(steps) == 4).all()


# -- E2E across buses ------------------------------------------------------------------


def _e2e_dict():
    data = dual_dict()
    data["dbc"] = [str(DATA / "quadvote.dbc"), str(DATA.parents[1] / "dbc" / "quadvote_e2e.dbc")]
    data["e2e_status"] = None
    data.pop("reset")  # an unprotected Reset source next to protected inputs is refused
    for var in data["variables"]:
        var["e2e"] = {"profile": 1}
        var.pop("reset")
    return data


def test_e2e_a_frame_repeated_on_the_other_bus_is_no_repeated_counter() -> None:
    config = parse_config(_e2e_dict(), "e2e.yaml", DATA)
    gw, _, steps = _run(config, dual_scenario(config, 1.0))
    assert gw.pipeline.stats.e2e_failures == 0
    assert (
        gw.pipeline.redundancy.counts[1].duplicates + gw.pipeline.redundancy.counts[0].duplicates
        == 400
    )
    assert (_quality(steps) == 4).all()


def test_e2e_a_counter_repeated_on_one_bus_is_still_caught() -> None:
    config = parse_config(_e2e_dict(), "e2e.yaml", DATA)
    gw = build(config)
    sim = Simulation(dual_scenario(config, 0.2), gw.config, gw.db)
    frames = list(sim.frames())
    first = frames[0][0]
    key = (first.arbitration_id, bytes(first.data))
    # the sensor's frame k is sent again on A, and again on B (a stuck transmitter on B)
    copies = [m for m, _ in frames if (m.arbitration_id, bytes(m.data)) == key]
    assert [m.channel for m in copies[:2]] == ["A", "B"]
    t0 = frames[0][1]
    extra = [
        (can.Message(arbitration_id=first.arbitration_id, is_extended_id=False, data=first.data,
                     channel=bus), t0 + dt)
        for bus, dt in (("A", 1e-4), ("B", 2e-4))
    ]  # fmt: skip
    ordered = sorted([*frames, *extra], key=lambda x: x[1])
    stepper = Stepper(gw.pipeline, gw.settings, sim.spec.start_s)
    list(stepper.run(ordered, until=sim.spec.start_s + 0.2))
    report = gw.pipeline.e2e_report()["AOA"][1]
    assert report["repeated"] == 2, report  # A's repeat, and B's own repeat
    assert gw.pipeline.stats.e2e_failures == 2


# -- a babbling bus, the bus status frame, replay ------------------------------------------


def test_a_babbling_node_on_one_bus_changes_no_vote() -> None:
    config = dual_config()
    scenario = dual_scenario(
        config, 2.0, {"B": {"babble": {"start_s": 0.5, "end_s": 1.5, "rate_hz": 20000}}}
    )
    gw, _, steps = _run(config, scenario)
    a, b = gw.pipeline.redundancy.counts
    assert b.frames == 4 * 200 + 20000  # the flood: a second at 20 kHz, on B alone
    assert a.frames == 4 * 200
    assert gw.pipeline.stats.unknown_id == 20000
    assert (_quality(steps) == 4).all()


def test_the_bus_status_frame_has_a_page_per_bus_with_its_health() -> None:
    config = dual_config()
    scenario = dual_scenario(config, 3.0, {"A": {"cut": {"start_s": 1.0, "end_s": 3.0}}})
    gw, stepper, steps = _run(config, scenario)
    db = gw.db
    msg = db.get_message_by_name("QV_BusStatus")
    t_end = steps[-1].t
    pages = [gw.pipeline.bus_status_frame(t_end), gw.pipeline.bus_status_frame(t_end)]
    a, b = (decode(msg, f.data) for f in pages)
    assert (a["QV_BusPage"], b["QV_BusPage"]) == (0, 1)
    assert a["QV_A_Up"] == 0 and b["QV_B_Up"] == 1
    assert a["QV_A_Frames"] == 400 and b["QV_B_Frames"] == 1200 % 65536
    assert 1990 <= a["QV_A_SilentMs"] <= 2010 and b["QV_B_SilentMs"] <= 10
    frames = stepper.status_frames()
    ids = [f.arbitration_id for f in frames]
    assert msg.frame_id in ids  # sent with the status frames, one page each time


@pytest.mark.parametrize("fmt", ["blf", "asc", "log"])
def test_a_dual_bus_log_maps_its_channels_to_the_buses(tmp_path, fmt) -> None:
    config = dual_config()
    scenario = dual_scenario(config, 1.0, {"A": {"cut": {"start_s": 0.5, "end_s": 1.0}}})
    gw = build(config)
    sim = Simulation(scenario, gw.config, gw.db)
    out = tmp_path / f"dual.{fmt}"
    write_simulation(sim, out, fmt, truth=False)
    raw = {str(m.channel) for m, _ in read_logs([out])}
    assert raw == ({"a", "b"} if fmt == "log" else {"0", "1"})
    logs = read_logs([out], buses=log_channel_map(config.buses))
    frames = list(logs)
    assert {m.channel for m, _ in frames} == {"A", "B"}
    assert sum(m.channel == "A" for m, _ in frames) == 4 * 50
    stepper = Stepper(gw.pipeline, gw.settings, sim.spec.start_s)
    steps = list(stepper.run(frames, until=sim.spec.start_s + 1.0))
    assert (_quality(steps) == 4).all()
    assert load_config_dbc(config) is not None


def test_quadvote_dbc_writes_the_bus_status_frame_and_check_config_checks_it(tmp_path) -> None:
    """A dual config on a DBC without QV_BusStatus: the default is not sent; ``quadvote
    dbc`` writes it (a page per bus) and the config with both DBCs is clean; a page signal
    missing from a DBC is a one-line error naming it."""
    import cantools
    import yaml

    from gateway.canbus import dbcgen
    from gateway.canbus.check import check
    from gateway.canbus.dbctext import render_own

    data = dual_dict()
    data["bus"][0]["name"], data["bus"][1]["name"] = "Left", "Right"
    data["bus_status"] = {"message": "QV_Buses", "frame_id": 0x3F5}
    config = parse_config(data, "dual.yaml", DATA)
    db = load_config_dbc(config)
    messages = dbcgen.plan(config, db)
    assert [m.name for m in messages] == ["QV_Buses"]
    path = tmp_path / "own.dbc"
    path.write_text(render_own(config, messages, "own"))
    data["dbc"] = [data["dbc"], str(path)]
    both = parse_config(data, "dual.yaml", DATA)
    report = check(both, load_config_dbc(both))
    assert not report.errors, report.errors
    own = cantools.database.load_file(str(path))
    assert own.get_message_by_name("QV_Buses").get_signal_by_name("QV_Right_SilentMs").length == 16
    # one signal missing: the error names the page and the signal
    text = path.read_text().replace(
        " SG_ QV_Right_Frames m1 : 8|16@1+ (1,0) [0|65535]",
        " SG_ QV_Right_Framez m1 : 8|16@1+ (1,0) [0|65535]",
    )
    path.write_text(text)
    report = check(both, load_config_dbc(both))
    lines = [report.line(e) for e in report.errors]
    assert any(
        "signal 'QV_Right_Frames' of page 1 (bus Right) is not in QV_Buses" in x for x in lines
    ), lines
    assert yaml.safe_dump(data)  # the mapping is a config file as it is
