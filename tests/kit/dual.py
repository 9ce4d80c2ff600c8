"""Two redundant buses (A and B) for the tests: the demo config on two virtual channels,
the simulator's frames on each bus they go on, and the live loop on both."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from gateway.canbus.bus import GatewayBus
from gateway.canbus.busset import BusSet
from gateway.daemon import builder
from gateway.daemon.loop import Loop
from gateway.files.config import GatewayConfig, parse_config
from gateway.tools.play import Pacer, Player
from gateway.tools.simulate import ScenarioSpec, Simulation, parse_scenario
from kit.built import Built
from kit.configs import demo_dict
from kit.live import Sensors, unique_channel
from kit.paths import DATA


def dual_dict(
    timeout_s: float | None = None, *, split: bool = False, channels: tuple[str, str] = ("a", "b")
) -> dict[str, Any]:
    """The demo config on buses A and B (virtual ``channels``), with the bus status frame;
    ``split``: lanes 1-2 accepted from A only, lanes 3-4 from B only."""
    data = demo_dict(timeout_s)
    data["bus"] = [
        {"name": "A", "interface": "virtual", "channel": channels[0]},
        {"name": "B", "interface": "virtual", "channel": channels[1]},
    ]
    data["bus_status"] = "QV_BusStatus"
    data["status"] = ["QV_Status", "QV_Health"]
    if split:
        for var in data["variables"]:
            for j, sensor in enumerate(var["sensors"]):
                sensor["buses"] = ["A"] if j < 2 else ["B"]
    return data


def dual_config(timeout_s: float | None = None, **kw: Any) -> GatewayConfig:
    return parse_config(dual_dict(timeout_s, **kw), "<test dual.yaml>", DATA)


def dual_scenario(
    config: GatewayConfig, duration_s: float = 3600.0, buses: dict[str, Any] | None = None
) -> ScenarioSpec:
    """Every sensor constant at the paper's initial values, valid; ``buses``: the
    scenario's bus faults (cut, babble, delay_s)."""
    values = (3.4, 3.2, 3.0, 2.9)
    data: dict[str, Any] = {
        "duration_s": duration_s,
        "phase_s": 0.3 / config.rate_hz,
        "variables": {
            var.name: {
                "truth": {"kind": "constant", "value": 3.125},
                "sensors": [{"value": {"kind": "constant", "value": x}} for x in values],
            }
            for var in config.variables
        },
    }
    if buses:
        data["buses"] = buses
    return parse_scenario(data, "<kit: dual-bus scenario>", DATA)


@dataclass
class DualRig(Built):
    """The gateway on buses A and B (virtual channels of its own), its bus set and loop."""

    gw: builder.Gateway
    channels: dict[str, str]
    buses: BusSet
    loop: Loop
    allow: dict[str, threading.Event]  # clear one: that bus cannot be reopened
    opened: dict[str, list[can.BusABC]]

    def vbus(self, name: str) -> can.BusABC:
        return can.Bus(interface="virtual", channel=self.channels[name], receive_own_messages=False)

    def cut(self, name: str) -> None:
        """Bus ``name`` goes away and stays away (its reopen fails)."""
        self.allow[name].clear()
        self.opened[name][-1].shutdown()

    def out_ids(self) -> set[int]:
        return {
            self.db.get_message_by_name(v.output.message).frame_id for v in self.config.variables
        }


def make_dual_rig(
    mode: str = "timer", timeout_s: float = 0.25, **kw: Any
) -> DualRig:  # fmt: skip
    channels = {"A": unique_channel("qv-a"), "B": unique_channel("qv-b")}
    config = dual_config(timeout_s, channels=(channels["A"], channels["B"]), **kw)
    gw = builder.build(config, mode=mode)
    allow = {n: threading.Event() for n in channels}
    opened: dict[str, list[can.BusABC]] = {n: [] for n in channels}
    buses = []
    for name, channel in channels.items():
        allow[name].set()

        def opener(name: str = name, channel: str = channel) -> can.BusABC:
            if not allow[name].is_set():
                raise OSError(19, "No such device")
            bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
            opened[name].append(bus)
            return bus

        buses.append(GatewayBus(opener, name=f"virtual:{channel}", resume_s=0.2))
    bus_set = BusSet(buses, list(channels))
    return DualRig(gw, channels, bus_set, Loop.of(gw, bus_set), allow, opened)


class DualSensors(Sensors):
    """The simulator's frames of ``scenario`` on each bus they go on, at their times on the
    monotonic clock, by ``quadvote play``'s player onto a bus set of its own."""

    def __init__(self, rig: DualRig, scenario: ScenarioSpec | None = None) -> None:
        threading.Thread.__init__(self, name="test-dual-sensors", daemon=True)
        spec = scenario or dual_scenario(rig.config)
        self.sim = Simulation(spec, rig.config, rig.db)
        senders = [
            GatewayBus(lambda n=n: rig.vbus(n), name=f"{n} (test sensors)") for n in rig.channels
        ]
        self.bus = BusSet(senders, list(rig.channels))  # type: ignore[assignment]
        self.pacer = Pacer()
        self.player = Player(self.bus, self.pacer, on_sent=self._sent)
        self._first = self.sim.spec.start_s + self.sim.spec.phase_s
        self.cycles = 0


def collect(bus: can.BusABC, into: list[can.Message], keep: Callable[[can.Message], bool]) -> None:
    """Everything queued on ``bus`` that ``keep`` wants."""
    while (m := bus.recv(0)) is not None:
        if keep(m):
            into.append(m)
