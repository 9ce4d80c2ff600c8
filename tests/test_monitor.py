"""``quadvote monitor``: the view model on virtual time, its screen, its command line.

The gateway runs on the stepping core with the simulator's fault scenarios
(config/scenarios); its input, output and status frames are merged in time order
and fed to the view model (:class:`gateway.tools.monitor.model.Monitor`), which
sees only frames. What it says is checked against what the gateway itself said
(its fault events) and against the paper's fault kinds, lane by lane.
"""

from __future__ import annotations

import json
import math
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import pytest
import yaml
from kit import BENCH16_YAML, BENCH_DBC, BENCH_YAML, ROOT, VirtualGateway, bench_dict, write_config
from rich.console import Console

from gateway.cli import main
from gateway.daemon.builder import build, load
from gateway.files.config import load_config
from gateway.tools.monitor import lanes
from gateway.tools.monitor.model import SILENT_PERIODS, Monitor, View, observe
from gateway.tools.monitor.render import Screen, lines, snapshot
from gateway.tools.simulate import Simulation, load_scenario, parse_scenario
from gateway.voter.roles import BY_NAME, EVENT_ROLES

SCENARIOS = ROOT / "config" / "scenarios"

#: the bench DBC with AOA_Vote carrying every flag of the role table: the instantaneous
#: miscompare and the possible oscillation in place of the faded value
_FADED = ' SG_ AOA_Faded : 16|16@1- (0.01,0) [-30|45] "deg" FCC\n'
_EVERY_FLAG = "".join(
    f' SG_ AOA_{name}{n} : {bit + n - 1}|1@1+ (1,0) [0|1] "" FCC\n'
    for name, bit in (("Inst", 16), ("OscPossible", 20))
    for n in (1, 2, 3, 4)
)


@pytest.fixture(scope="module")
def every_flag(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The bench config on a DBC whose AOA output frame carries every flag role."""
    d = tmp_path_factory.mktemp("every-flag")
    text = BENCH_DBC.read_text()
    assert _FADED in text
    (d / "bench.dbc").write_text(text.replace(_FADED, _EVERY_FLAG))
    data = bench_dict()
    data["dbc"] = str(d / "bench.dbc")
    return load_config(write_config(d, data))


@dataclass
class Run:
    """A scenario through the gateway on virtual time: every frame on the bus, in order."""

    config: Any
    db: Any
    frames: list[tuple[can.Message, float]]  # inputs and the gateway's frames, time order
    events: list[Any]  # the gateway's own fault events
    origin: float

    def monitor(self, until: float = math.inf, drop: Any = None) -> Monitor:
        m = Monitor(self.config, self.db, start=self.origin)
        for msg, t in self.frames:
            if t > until:
                break
            if drop is None or not drop(msg, t):
                m.feed(msg, t)
        return m

    def view(self, at: float) -> View:
        return observe(self.config, self.db, self.frames, at, start=self.origin)


def run(config: Any, spec: Any, extra: list[tuple[can.Message, float]] = ()) -> Run:
    """``spec`` through the gateway of ``config``; ``extra`` frames (a Reset) merged in."""
    origin = spec.start_s
    vg = VirtualGateway(config, origin=origin)
    inputs = sorted([*Simulation(spec, vg.config, vg.db).frames(), *extra], key=lambda p: p[1])
    sent: list[tuple[can.Message, float]] = []
    events = []
    for step in vg.stepper.run(iter(inputs)):
        sent += [(f, step.t) for f in step.result.frames]
        events += step.result.events
        if step.status_due:
            sent += [(f, step.t) for f in vg.stepper.status_frames()]
    # a receiver hears a cycle's inputs before the frames voted on them
    frames = sorted(
        [(m, t, 0, i) for i, (m, t) in enumerate(inputs)]
        + [(m, t, 1, i) for i, (m, t) in enumerate(sent)],
        key=lambda x: (x[1], x[2], x[3]),
    )
    return Run(vg.config, vg.db, [(m, t) for m, t, _, _ in frames], events, origin)


@pytest.fixture(scope="module")
def runs(every_flag: Any) -> dict[str, Run]:
    out = {}
    for name in ("bias", "invalid", "dropout", "oscillation", "split", "stuck"):
        out[name] = run(every_flag, load_scenario(SCENARIOS / f"{name}.yaml"))
    # saturation.yaml saturates inside the range (a miscompare): this one above it
    out["range"] = run(
        every_flag, load_scenario(ROOT / "tests" / "fixtures" / "monitor_range.yaml")
    )
    return out


def _key(e: Any) -> tuple[Any, ...]:
    return (round(float(e.t), 9), e.variable, e.signal or 0, e.kind, e.state)


@pytest.mark.parametrize(
    "name", ["bias", "range", "invalid", "dropout", "oscillation", "split", "stuck"]
)
def test_the_events_seen_on_the_bus_are_the_gateways_own(runs: dict[str, Run], name: str) -> None:
    """From the frames alone, every fault event the gateway raised, at its step, and no other."""
    r = runs[name]
    view = r.monitor().view(r.frames[-1][1])
    kinds = {role.name for role in EVENT_ROLES}
    seen = sorted(_key(e) for e in view.events if e.kind in kinds)
    said = sorted(_key(e) for e in r.events if e.kind in kinds)
    assert said, "the scenario raised no fault event"
    assert seen == said


#: (scenario, signal, role, the time within the fault the view is asked at)
FAULTS = [
    ("invalid", 3, "flagged", 4.9),  # 2.3.1: validity bit 0 on sensor 3 from 3 s to 5 s
    ("dropout", 1, "flagged", 5.9),  # 2.3.1: sensor 1 silent from 4 s to 6 s
    ("bias", 2, "inst", 5.5),  # 2.3.2: instantaneous, then persistent
    ("bias", 2, "miscompare", 20.0),
    ("range", 2, "range", 6.0),  # 2.3.3: sensor 2 at 50 deg, above the range (45)
    ("oscillation", 3, "osc_possible", 5.5),  # 2.3.4: possible, then confirmed
    ("oscillation", 3, "osc", 9.5),
]


@pytest.mark.parametrize(("name", "signal", "role", "at"), FAULTS)
def test_every_fault_kind_of_the_paper_shows_on_its_lane_with_its_reason(
    runs: dict[str, Run], name: str, signal: int, role: str, at: float
) -> None:
    r = runs[name]
    view = r.view(r.origin + at)
    aoa = view.variable("AOA")
    lane = aoa.lanes[signal - 1]
    section = BY_NAME[role].section
    assert role in [x.name for x in lane.reasons]
    assert any(x.section == section for x in lane.reasons)
    assert lane.voted is (role == "osc_possible")  # a possible oscillation is still voted
    for other in aoa.lanes:  # the other lanes: in the vote, no reason
        if other.signal != signal:
            assert other.voted and other.valid and not other.reasons, other
    assert any(f"S{signal} " in f and role in f for f in aoa.faults)
    if role != "inst" and role != "osc_possible":  # a fault takes the validity away
        assert lane.valid is False
        assert aoa.quality == 3
    # the screen says it: the lane's reason in the role table's words, with its section
    text = snapshot(view, Screen(origin=r.origin), width=140)
    line = next(x for x in text.splitlines() if x.startswith(f"  S{signal} "))
    assert lanes.label(BY_NAME[role]) in line and f"§{section}" in line
    assert ("voted" if role == "osc_possible" else "OUT") in line


def test_a_lane_with_validity_bit_0_is_held_then_flagged(runs: dict[str, Run]) -> None:
    r = runs["invalid"]
    early = r.view(r.origin + 3.015).variable("AOA").lanes[2]  # 2 cycles in: held
    assert early.input_valid is False and early.valid is True
    assert [(x.name, x.detail) for x in early.reasons] == [("held", "validity bit 0")]
    later = r.view(r.origin + 3.5).variable("AOA").lanes[2]  # then flagged (2.3.1)
    assert [x.name for x in later.reasons] == ["flagged", "held"] and later.valid is False
    r = runs["dropout"]
    gone = r.view(r.origin + 4.1).variable("AOA").lanes[0]
    assert gone.input_valid is False and gone.reasons[-1].detail == "timed out"


def test_healing_after_the_fault_clears(runs: dict[str, Run]) -> None:
    """Bias ends at 25 s: the miscompare clears, the lane heals for the healing time."""
    r = runs["bias"]
    cleared = next(
        e for e in r.events if e.kind == "miscompare" and e.state == "cleared" and e.signal == 2
    )
    lane = r.view(cleared.t + 1.0).variable("AOA").lanes[1]
    assert [x.name for x in lane.reasons] == ["healing"]
    heal = r.config.variable("AOA").params.consolidation.healing_s
    assert lane.reasons[0].detail == f"back at {cleared.t + heal:.2f} s"


def test_a_split_is_suspected_then_confirmed_and_fails_every_lane(runs: dict[str, Run]) -> None:
    r = runs["split"]
    events = r.monitor().view(r.frames[-1][1]).events
    declared = {e.kind: e.t for e in events if e.state == "declared" and e.signal is None}
    assert declared["split_suspected"] < declared["split_confirmed"]
    during = r.view(declared["split_suspected"] + 0.001).variable("AOA")
    assert during.split_suspected and not during.split_confirmed
    assert during.faults == ("split suspected",)
    after = r.view(declared["split_confirmed"] + 1.0).variable("AOA")
    assert after.split_confirmed and after.quality == 0
    assert after.faults == ("split confirmed",)
    for lane in after.lanes:
        assert lane.valid is False and not lane.voted
        assert [x.name for x in lane.reasons] == ["split_confirmed"]
        assert lane.input_valid is True  # the sensors are fine: the voter failed them


def _reset_frames(db: Any, t: float) -> list[tuple[can.Message, float]]:
    from gateway.canbus.codec import make_frame

    msg = db.get_message_by_name("QV_Reset")
    on = {s.name: 0 for s in msg.signals} | {"QV_ResetAll": 1}
    off = {s.name: 0 for s in msg.signals}
    # a source must be seen at 0 before a rising edge is a Reset (gateway.core.reset)
    return [
        (make_frame(msg, msg.encode(off)), t - 0.2),
        (make_frame(msg, msg.encode(on)), t),
        (make_frame(msg, msg.encode(off)), t + 0.2),
    ]


def test_a_reset_shows_applied_and_clears_the_split(every_flag: Any) -> None:
    spec = load_scenario(SCENARIOS / "split.yaml")
    probe = run(every_flag, spec)
    confirmed = next(e.t for e in probe.events if e.kind == "split_confirmed")
    t_reset = confirmed + 2.0005
    r = run(every_flag, spec, _reset_frames(probe.db, t_reset))
    applied = [e for e in r.events if e.kind == "reset" and e.state == "applied"]
    assert applied and all(e.t > t_reset for e in applied)
    view = r.view(applied[0].t + 0.001)
    seen = [e for e in view.events if e.kind == "reset" and e.variable == "AOA"]
    assert seen and seen[0].state == "applied" and seen[0].t == applied[0].t
    aoa = view.variable("AOA")
    assert aoa.reset and aoa.reset_at == applied[0].t
    assert not aoa.split_confirmed  # the Reset cleared it (it is suspected again, R-D-13)
    later = r.view(applied[0].t + 0.5).variable("AOA")
    assert not later.reset and later.reset_at == applied[0].t
    text = snapshot(view, Screen(origin=r.origin), width=100)
    assert f"Reset applied at {applied[0].t - r.origin:.2f} s" in text
    assert "AOA reset applied" in text


def test_the_gateway_is_silent_after_three_missed_heartbeats(runs: dict[str, Run]) -> None:
    r = runs["stuck"]
    period = r.config.period_s * r.config.status_every
    stop = r.origin + 5.0  # the gateway stops sending here; the sensors go on
    ids = {r.db.get_message_by_name(n).frame_id for n in ("QV_Status", "QV_Health")}
    ids |= {r.db.get_message_by_name(v.output.message).frame_id for v in r.config.variables}

    def dead(msg: can.Message, t: float) -> bool:
        return msg.arbitration_id in ids and stop < t < stop + 2.0

    m = r.monitor(stop + 1.0, drop=dead)
    last = max(t for msg, t in r.frames if t <= stop and msg.arbitration_id in ids)
    alive = m.view(last + (SILENT_PERIODS - 0.5) * period).gateway
    assert not alive.silent
    assert alive.age_s == pytest.approx((SILENT_PERIODS - 0.5) * period, abs=1e-6)
    view = m.view(last + (SILENT_PERIODS + 0.5) * period)
    assert view.gateway.silent
    assert view.events[0].kind == "heartbeat" and view.events[0].state == "silent"
    assert "SILENT" in snapshot(view, Screen(origin=r.origin))
    # it comes back: an event says how long it was silent
    m = r.monitor(stop + 2.5, drop=dead)
    back = m.view(stop + 2.5)
    assert not back.gateway.silent
    event = next(e for e in back.events if e.state == "back")
    assert event.detail.startswith("silent 2.0")
    # a gateway never heard is silent three periods after the watching began
    never = Monitor(r.config, r.db, start=0.0)
    assert not never.view((SILENT_PERIODS - 0.5) * period).gateway.silent
    assert never.view((SILENT_PERIODS + 0.5) * period).gateway.silent


def test_the_counters_and_the_mode_come_from_the_heartbeat_and_health_frames(
    runs: dict[str, Run],
) -> None:
    r = runs["bias"]
    gw = r.view(r.frames[-1][1]).gateway
    steps = round((r.frames[-1][1] - r.origin) / r.config.period_s)
    assert gw.counters["cycles"] == pytest.approx(steps % 65536, abs=2)
    assert gw.mode == "timer" and gw.health_heard
    for role in ("overruns", "frames_shed", "disconnects", "record_dropped", "backlog_cycles"):
        assert gw.counters[role] == 0


def test_a_missed_output_frame_is_counted_from_the_rolling_counter(runs: dict[str, Run]) -> None:
    r = runs["bias"]
    aoa = r.db.get_message_by_name("AOA_Vote").frame_id
    dropped = [0]

    def drop(msg: can.Message, t: float) -> bool:
        if msg.arbitration_id == aoa and r.origin + 3.0 < t < r.origin + 3.035:
            dropped[0] += 1
            return True
        return False

    v = r.monitor(r.origin + 5.0, drop=drop).view(r.origin + 5.0).variable("AOA")
    assert dropped[0] == 3 and v.missed == 3


def test_bad_frames_are_counted_and_never_break_the_view(runs: dict[str, Run]) -> None:
    """Wrong lengths (a DBC that does not match the gateway's), random payloads, unknown
    ids, error and remote frames: counted, and the view and the screen still work."""
    r = runs["bias"]
    m = r.monitor(r.origin + 10.0)
    ids = [*sorted({msg.arbitration_id for msg, _ in r.frames}), 0x7A5, 0x123]
    rng = random.Random(23)
    t = r.origin + 10.0
    for k in range(2000):
        t += 1e-4
        arb = rng.choice(ids)
        data = bytes(rng.randrange(256) for _ in range(rng.choice((0, 3, 8, 8, 8))))
        m.feed(can.Message(arbitration_id=arb, data=data, is_extended_id=False), t)
        if k % 100 == 0:
            m.feed(can.Message(arbitration_id=0x40, is_error_frame=True), t)
            m.feed(can.Message(arbitration_id=arb, is_remote_frame=True), t)
    view = m.view(t)
    assert view.bus.bad > 0 and "AOA_Vote" in view.bus.undecodable
    assert view.bus.unknown >= 20 and view.bus.error_frames == 20
    json.dumps(view.as_json())
    for width, height in ((80, 24), (40, 10), (200, 60)):
        assert len(lines(view, Screen(), width, height)) <= height
    assert "UNDECODABLE" in _screen(view, 120, 30)


def test_a_wrong_dbc_shows_a_counter(tmp_path: Path, runs: dict[str, Run]) -> None:
    """The monitor on a DBC whose AOA_Vote is 6 bytes: the gateway's frames do not decode."""
    text = BENCH_DBC.read_text()
    short = text.replace("BO_ 768 AOA_Vote: 8", "BO_ 768 AOA_Vote: 6")
    short = "\n".join(
        x
        for x in short.splitlines()
        if not any(f" AOA_{n}" in x for n in ("Flagged", "Osc", "Split", "Reset", "Counter"))
    )
    (tmp_path / "short.dbc").write_text(short)
    data = bench_dict()
    data["dbc"] = str(tmp_path / "short.dbc")
    gw = build(load_config(write_config(tmp_path, data)))
    r = runs["bias"]
    view = observe(gw.config, gw.db, r.frames, r.origin + 3.0, start=r.origin)
    assert view.bus.undecodable == {"AOA_Vote": 300}
    assert not view.variable("AOA").heard and view.variable("PITCH_RATE").heard


def _screen(view: View, width: int, height: int, screen: Screen | None = None) -> str:
    console = Console(width=width, height=height, color_system=None, force_terminal=True)
    with console.capture() as cap:
        for line in lines(view, screen or Screen(), width, height):
            console.print(line, soft_wrap=False, crop=True)
    return cap.get()


def test_an_80x24_screen_holds_every_part(runs: dict[str, Run]) -> None:
    r = runs["bias"]
    view = r.view(r.origin + 20.0)
    text = _screen(view, 80, 24, Screen(origin=r.origin))
    rows = text.splitlines()
    assert len(rows) <= 24 and all(len(x) <= 80 for x in rows)
    assert rows[0].startswith("quadvote monitor")
    assert any(x.startswith("> AOA") and "S2 miscompare" in x for x in rows)
    assert any(x.startswith("  S2 ") and "OUT: persistent miscompare" in x for x in rows)
    assert any("events (newest first)" in x for x in rows)
    assert any("AOA S2 miscompare declared" in x for x in rows)
    assert rows[-1].startswith("q quit")
    spark = next(x for x in rows if x.startswith("  S1 "))
    assert any(c in spark for c in lanes.BARS)


def test_sixteen_variables_are_paged(tmp_path: Path) -> None:
    gw = load(BENCH16_YAML)
    names = [v.name for v in gw.config.variables]
    assert len(names) == 16
    view = Monitor(gw.config, gw.db).view(0.0)
    first = _screen(view, 80, 24, Screen(selected=0))
    assert "page 1/" in first and f"> {names[0]}" in first
    assert names[15] not in first
    last = _screen(view, 80, 24, Screen(selected=15))
    pages = first.split("page 1/")[1][0]
    assert f"page {pages}/{pages}" in last
    assert f"> {names[15]}" in last
    assert len(last.splitlines()) <= 24
    tall = _screen(view, 120, 60, Screen(selected=15))
    assert "page" not in tall.splitlines()[5]  # 60 rows hold all sixteen
    assert all(n in tall for n in names)


def test_the_json_view_is_whole_and_valid(runs: dict[str, Run]) -> None:
    r = runs["range"]
    doc = json.loads(json.dumps(r.view(r.origin + 6.0).as_json(), allow_nan=False))
    aoa = next(v for v in doc["variables"] if v["name"] == "AOA")
    assert aoa["faults"] == ["S2 range"] and aoa["quality"] == 3
    assert aoa["lanes"][1]["reasons"] == ["range"] and aoa["lanes"][1]["valid"] is False
    assert doc["gateway"]["silent"] is False and "cycles" in doc["gateway"]["counters"]
    assert doc["events"][0]["text"]


def test_sparkline_and_buckets() -> None:
    assert lanes.sparkline([0.0, 0.5, 1.0, math.nan], 0.0, 1.0) == "▁▅█ "
    assert lanes.sparkline([2.0, 2.0], 2.0, 2.0) == "▄▄"
    b = lanes.bucket([0.0, 0.4, 0.6, 1.9], [1.0, 2.0, 3.0, 4.0], 0.0, 2.0, 4)
    assert b[:2] == [2.0, 3.0] and math.isnan(b[2]) and b[3] == 4.0


def test_the_shared_lane_words_follow_the_role_table() -> None:
    """Every flag role of the table is a reason, with its section, in table order."""
    every = {(r.name, lane) for r in lanes.LANE_REASONS for lane in (0, 1, 2, 3)}
    every |= {(r.name, None) for r in lanes.VARIABLE_REASONS}
    reasons = lanes.flag_reasons(lambda role, lane: (role, lane) in every, 1)
    assert [x.name for x in reasons] == [r.name for r in lanes.LANE_REASONS] + [
        r.name for r in lanes.VARIABLE_REASONS
    ]
    assert all(x.section == BY_NAME[x.name].section for x in reasons)
    assert lanes.flag_reasons(lambda role, lane: None, 0) == []
    lane = lanes.LaneView(2, 3.41, False, tuple(reasons[:1]))
    assert lanes.lane_text(lane, wide=True).startswith("  S2  input    3.41  OUT: ")


# ------------------------------------------------------------------------ the command


def _replayed_log(tmp_path: Path, scenario: str = "bias") -> Path:
    """A scenario simulated and replayed: the log has the sensors' and the gateway's frames."""
    sim_log = tmp_path / f"{scenario}.blf"
    assert (
        main(
            [
                "simulate",
                str(SCENARIOS / f"{scenario}.yaml"),
                "-c",
                str(BENCH_YAML),
                "-o",
                str(sim_log),
            ]
        )
        == 0
    )
    out = tmp_path / "out"
    assert (
        main(["replay", str(sim_log), "-c", str(BENCH_YAML), "-o", str(out), "--no-progress"]) == 0
    )
    return out / f"{scenario}.blf"


def test_once_and_json_on_a_replayed_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _replayed_log(tmp_path)
    capsys.readouterr()
    cfg = str(BENCH_YAML)
    assert (
        main(["monitor", "-c", cfg, "--log", str(log), "--speed", "200", "--once", "--width", "80"])
        == 0
    )
    text = capsys.readouterr().out
    assert "log ended after" in text
    assert "AOA S2 miscompare declared" in text and "AOA S2 miscompare cleared" in text
    assert (
        main(
            [
                "monitor",
                "-c",
                cfg,
                "--log",
                str(log),
                "--speed",
                "400",
                "--json",
                "--interval",
                "0.02",
            ]
        )
        == 0
    )
    docs = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(docs) >= 3 and docs[-1]["ended"].startswith("log ended")
    faults = [next(v for v in d["variables"] if v["name"] == "AOA")["faults"] for d in docs]
    assert ["S2 miscompare"] in faults


def test_json_needs_no_rich(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """--json on a machine without the monitor extra (the vcan bench's guest ships none:
    there ``quadvote monitor --json`` died with a ModuleNotFoundError traceback, because
    the screen's module was imported for every output); --once then says what to install."""
    import sys

    log = _replayed_log(tmp_path)
    capsys.readouterr()
    for name in [m for m in sys.modules if m == "rich" or m.startswith("rich.")]:
        monkeypatch.setitem(sys.modules, name, None)  # import rich... raises ImportError
    for name in [m for m in sys.modules if m.startswith("gateway.tools.monitor.")]:
        monkeypatch.delitem(sys.modules, name)  # imported again, without rich
    cfg = str(BENCH_YAML)
    argv = ["monitor", "-c", cfg, "--log", str(log), "--speed", "400", "--json"]
    assert main([*argv, "--interval", "0.05"]) == 0
    out, err = capsys.readouterr()
    docs = [json.loads(x) for x in out.splitlines()]
    assert err == "" and docs and docs[-1]["ended"].startswith("log ended")
    assert "gateway.tools.monitor.render" not in sys.modules
    assert main(["monitor", "-c", cfg, "--log", str(log), "--once"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'quadvote[monitor]'" in err


def test_no_terminal_is_a_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["monitor", "-c", str(BENCH_YAML)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: quadvote monitor needs a terminal")
    assert "--once" in err and "--json" in err


@pytest.mark.parametrize(
    ("interface", "channel", "words"),
    [
        ("socketcan", "vcan0", "cannot open socketcan channel vcan0"),
        ("nosuchbus", "x", "cannot open nosuchbus channel x"),
    ],
)
def test_an_interface_that_cannot_be_opened_is_a_one_line_error(
    capsys: pytest.CaptureFixture[str], interface: str, channel: str, words: str
) -> None:
    import socket

    if interface == "socketcan":
        try:
            socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
            pytest.skip("this kernel has CAN sockets")
        except OSError:
            pass
    code = main(
        ["monitor", "-c", str(BENCH_YAML), "--interface", interface, "--channel", channel, "--json"]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith(f"error: {words}")


def test_a_scenario_yaml_runs_on_any_config_variable_subset(every_flag: Any) -> None:
    """A scenario of one variable leaves the others unheard: never heard, not an error."""
    spec = parse_scenario(
        yaml.safe_load("duration_s: 1\nvariables:\n  AOA: {truth: {kind: constant, value: 3.0}}\n"),
        "<t>",
        ROOT,
    )
    r = run(every_flag, spec)
    v = r.view(r.origin + 0.5)
    assert all(lane.input_valid is None for lane in v.variable("AIRSPEED").lanes)
    assert all(lane.input_valid for lane in v.variable("AOA").lanes)
