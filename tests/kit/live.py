"""The live loop on python-can's virtual bus, for the tests of timing (marker ``realtime``).

Everything real: the virtual interface, the embedded DBC, the builder, the
loop; only the channel name is unique per test, so that tests never hear each
other. The sensors are the simulator's frames played on the wall clock, free of
the loop, so what these tests assert must hold on a slow, loaded machine:
counts and generous bounds.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from gateway.canbus.bus import GatewayBus
from gateway.daemon import builder
from gateway.daemon.loop import Loop
from gateway.daemon.reload import Reloader
from gateway.files.config import GatewayConfig, load_config
from gateway.tools.play import Pacer, Player
from gateway.tools.simulate import ScenarioSpec, Simulation, parse_scenario
from kit.built import Built
from kit.configs import TOLERANT_TIMEOUT_S, demo_config
from kit.virtual import STEADY


def unique_channel(prefix: str = "qv-test") -> str:
    return f"{prefix}-{uuid.uuid4().hex[:10]}"


@dataclass
class Rig(Built):
    """A gateway (built, its bus, its loop) on a virtual channel of its own."""

    gw: builder.Gateway
    channel: str
    bus: GatewayBus
    loop: Loop

    @property
    def pipeline(self) -> Any:
        return self.loop.pipeline

    def vbus(self, **kw: Any) -> can.BusABC:
        return can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False, **kw)

    def output_ids(self) -> list[int]:
        ids = [
            self.db.get_message_by_name(v.output.message).frame_id for v in self.config.variables
        ]
        if self.config.status is not None:
            ids.append(self.db.get_message_by_name(self.config.status.message).frame_id)
        return ids

    def monitor(self) -> can.BusABC:
        """A bus that hears everything (python-can's software filters would make ``recv(0)``
        return None at the first filtered-out frame): pick the outputs with :meth:`outputs`."""
        return self.vbus()

    def outputs(self, frames: Sequence[can.Message]) -> list[can.Message]:
        ids = set(self.output_ids())
        return [f for f in frames if f.arbitration_id in ids]


def make_rig(
    mode: str = "timer",
    config: GatewayConfig | None = None,
    *,
    opener: Callable[[], can.BusABC] | None = None,
    channel: str | None = None,
    **loop_kwargs: Any,
) -> Rig:
    """The demo config with tolerant timeouts (or ``config``) on a channel of its own."""
    channel = channel or unique_channel()
    config = (config or demo_config(TOLERANT_TIMEOUT_S)).with_bus(
        interface="virtual", channel=channel
    )
    gw = builder.build(config, mode=mode)
    bus = gw.open_bus() if opener is None else GatewayBus(opener, name=f"virtual:{channel}")
    return Rig(gw, channel, bus, Loop.of(gw, bus, **loop_kwargs))


def rig_from_file(path: Path, mode: str = "timer", **loop_kwargs: Any) -> Rig:
    """A rig on the config file ``path`` that reloads it as ``quadvote run`` does."""
    rig = make_rig(mode, load_config(path), **loop_kwargs)
    rig.loop.reloader = Reloader(path, interface="virtual", channel=rig.channel, mode=mode)
    return rig


def run_in_thread(loop: Loop, duration: float | None = None) -> threading.Thread:
    """Start ``loop.run`` in a thread and wait until its first slot began."""
    thread = threading.Thread(target=loop.run, args=(duration,), name="test-loop", daemon=True)
    thread.start()
    assert loop.running.wait(30.0), "the loop did not start"
    return thread


def steady_scenario(
    config: GatewayConfig,
    values: Sequence[float] = STEADY[0],
    *,
    duration_s: float = 3600.0,
    phase: float = 0.3,
) -> ScenarioSpec:
    """A simulator scenario: every variable's four sensors constant at ``values`` (the
    paper's initial values by default), all valid, each cycle's frames ``phase`` of a
    period into it."""
    mean = sum(values) / len(values)
    data = {
        "duration_s": duration_s,
        "phase_s": phase / config.rate_hz,
        "variables": {
            var.name: {
                "truth": {"kind": "constant", "value": mean},
                "sensors": [{"value": {"kind": "constant", "value": float(x)}} for x in values],
            }
            for var in config.variables
        },
    }
    return parse_scenario(data, "<kit: steady sensors>", Path("."))


class Sensors(threading.Thread):
    """The simulator's frames of ``scenario`` (default :func:`steady_scenario`) on the
    rig's channel, each at its time on the monotonic clock, by the player of
    ``quadvote play`` (:class:`gateway.tools.play.Player`): no sender of the tests' own.

    Cycle 0 leaves when the thread starts; :attr:`cycles` counts the cycles sent.
    """

    def __init__(self, rig: Rig, scenario: ScenarioSpec | None = None) -> None:
        super().__init__(name="test-sensors", daemon=True)
        self.rig = rig
        self.sim = Simulation(scenario or steady_scenario(rig.config), rig.config, rig.db)
        self.bus = GatewayBus(rig.vbus, name=f"virtual:{rig.channel} (test sensors)")
        self.pacer = Pacer()
        self.player = Player(self.bus, self.pacer, on_sent=self._sent)
        self._first = self.sim.spec.start_s + self.sim.spec.phase_s
        self.cycles = 0

    def _sent(self, msg: can.Message, t: float) -> None:
        self.cycles = round((t - self._first) * self.sim.rate_hz) + 1

    def run(self) -> None:
        self.pacer.wall0, self.pacer.t0 = time.monotonic(), self.sim.spec.start_s
        self.player.play((msg, t, 0) for msg, t in self.sim.frames())

    def stop(self) -> None:
        self.player.request_stop()
        self.join(5.0)
        self.bus.shutdown()


def drain(bus: can.BusABC, into: list[can.Message], wait: float = 0.0) -> list[can.Message]:
    """Everything queued on ``bus`` (waiting up to ``wait`` for the first frame)."""
    msg = bus.recv(wait) if wait else bus.recv(0)
    while msg is not None:
        into.append(msg)
        msg = bus.recv(0)
    return into


def decode_outputs(rig: Rig, frames: Sequence[can.Message], variable: int = 0) -> list[dict]:
    """Decoded output frames of one variable, in arrival order."""
    return rig.decode(frames, variable)


def wait_for(predicate: Callable[[], bool], timeout: float = 20.0, step: float = 0.005) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` passes (generous: loaded machines)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return predicate()
