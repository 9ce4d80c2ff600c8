"""Helpers of the loop tests: the embedded demo config on a virtual bus of its own.

Everything real: python-can's ``virtual`` interface, the embedded DBC, the
pipeline, the loop; only the channel name is unique per test so that tests
never hear each other.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml

from gateway.bus import GatewayBus
from gateway.codec import InputEncoder, decode
from gateway.config import load_config
from gateway.dbc import load_checked
from gateway.loop import Loop, LoopSettings, Reloaded, names_of
from gateway.pipeline import Pipeline

DATA = Path(__file__).resolve().parent.parent / "gateway" / "data"


def unique_channel(prefix: str = "qv-test") -> str:
    return f"{prefix}-{uuid.uuid4().hex[:10]}"


@dataclass
class Rig:
    """A gateway (config, db, pipeline, bus, loop) on a virtual channel of its own."""

    config: Any
    db: Any
    channel: str
    pipeline: Pipeline
    bus: GatewayBus
    loop: Loop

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


#: input timeout of the tests' free-running sensors: a sensor thread stalled by a
#: loaded machine for a few cycles must not look like a failed sensor
TOLERANT_TIMEOUT_S = 0.25


def demo_config(timeout_s: float | None = TOLERANT_TIMEOUT_S) -> Any:
    """The embedded demo config, with every sensor's input timeout set to ``timeout_s``."""
    from gateway.config import parse_config

    data = yaml.safe_load((DATA / "demo.yaml").read_text())
    if timeout_s is not None:
        for var in data["variables"]:
            var["timeout_s"] = timeout_s
    return parse_config(data, "<test demo.yaml>", DATA)


def make_rig(
    mode: str = "timer",
    config: Any = None,
    *,
    loop_kwargs: dict[str, Any] | None = None,
    opener: Callable[[], can.BusABC] | None = None,
    channel: str | None = None,
) -> Rig:
    channel = channel or unique_channel()
    config = (config or demo_config()).with_bus(interface="virtual", channel=channel)
    db, _ = load_checked(config)
    pipeline = Pipeline(config, db)
    if opener is None:
        bus = GatewayBus.open("virtual", channel, can_filters=pipeline.can_filters())
    else:
        bus = GatewayBus(opener, name=f"virtual:{channel}")
    settings = LoopSettings.from_config(config, mode)
    loop = Loop(pipeline, bus, settings, names=names_of(config), **(loop_kwargs or {}))
    return Rig(config, db, channel, pipeline, bus, loop)


class Sensors(threading.Thread):
    """Sends every variable's four sensor frames each period from ``values_at(k)``.

    ``values_at(k) -> (values[4], validities[4]) | None`` for cycle ``k`` of
    each variable (``None``: that cycle sends nothing). Frames leave at
    ``phase`` of each period on the monotonic clock.
    """

    def __init__(
        self,
        rig: Rig,
        values_at: Callable[[int], tuple[Sequence[float], Sequence[bool]] | None],
        phase: float = 0.3,
    ) -> None:
        super().__init__(name="test-sensors", daemon=True)
        self.rig = rig
        self.values_at = values_at
        self.phase = phase
        self.encoder = InputEncoder(rig.config, rig.db)
        self.bus = rig.vbus()
        self.stop_event = threading.Event()
        self.cycles = 0

    def run(self) -> None:
        period = 1.0 / self.rig.config.rate_hz
        nxt = time.monotonic() + self.phase * period
        k = 0
        while not self.stop_event.is_set():
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            row = self.values_at(k)
            if row is not None:
                for v in range(len(self.rig.config.variables)):
                    for frame in self.encoder.encode(v, row[0], row[1]):
                        self.bus.send(frame)
            self.cycles = k = k + 1
            nxt += period

    def stop(self) -> None:
        self.stop_event.set()
        self.join(2.0)
        self.bus.shutdown()


@dataclass
class Captured:
    frames: list[can.Message] = field(default_factory=list)


def drain(bus: can.BusABC, into: list[can.Message], wait: float = 0.0) -> list[can.Message]:
    """Everything queued on ``bus`` (waiting up to ``wait`` for the first frame)."""
    msg = bus.recv(wait) if wait else bus.recv(0)
    while msg is not None:
        into.append(msg)
        msg = bus.recv(0)
    return into


def decode_outputs(rig: Rig, frames: Sequence[can.Message], variable: int = 0) -> list[dict]:
    """Decoded output frames of one variable, in arrival order."""
    msg = rig.db.get_message_by_name(rig.config.variables[variable].output.message)
    return [decode(msg, bytes(f.data)) for f in frames if f.arbitration_id == msg.frame_id]


def wait_for(predicate: Callable[[], bool], timeout: float = 5.0, step: float = 0.005) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


def write_config(
    tmp: Path, name: str = "gw.yaml", timeout_s: float = TOLERANT_TIMEOUT_S, **changes: Any
) -> Path:
    """The embedded demo config as a file (absolute dbc/params paths), with top-level changes."""
    data = yaml.safe_load((DATA / "demo.yaml").read_text())
    data["dbc"] = str(DATA / "quadvote.dbc")
    for var in data["variables"]:
        var["timeout_s"] = timeout_s
        if isinstance(var.get("params"), str):
            var["params"] = str(DATA / var["params"])
    data.update(changes)
    path = tmp / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def file_reloader(path: Path, channel: str, mode: str | None = None) -> Callable[[], Reloaded]:
    """A reloader as ``quadvote run`` builds it: read, check, build a new pipeline."""

    def reload() -> Reloaded:
        config = load_config(path).with_bus(interface="virtual", channel=channel)
        db, _ = load_checked(config)
        return Reloaded(
            Pipeline(config, db),
            LoopSettings.from_config(config, mode),
            names_of(config),
            str(path),
        )

    return reload


def rig_from_file(path: Path, mode: str = "timer", **loop_kwargs: Any) -> Rig:
    rig = make_rig(mode, load_config(path))
    rig.loop.reloader = file_reloader(path, rig.channel, mode)
    for key, value in loop_kwargs.items():
        setattr(rig.loop, key, value)
    return rig
