"""How fast this machine can play the demo: a short calibration of a cycle's cost.

Before the live run, the first cycles of the scenario go once through everything
a demo cycle does, one after the other in one thread and as fast as they can:
the simulated sensors' frames sent on a virtual bus of their own, received by a
second gateway built from the same config, fed to its stepping core, one voter
step, the output frames sent and decoded by a listener on the sensors' node (as
in the live run), the step recorded for
the view, the status frame. The median wall time of one such cycle is what a
cycle costs on this machine now, its load included. Then 200 short sleeps
measure how late a sleeping thread wakes up here now (on a busy machine, the
loop's wake-up at each deadline is late by as much).

At ``--speed X`` a cycle is due every ``period / X`` real seconds, and the demo's
sensors send in the middle of it: a cycle votes its own frames when the loop's
wake-up and its work fit in half a period (:data:`HEADROOM`). So the speed this
machine holds is ``period / (2 * (cost + wake-up lateness))``, with the 99th
percentile of the wake-ups. It is an estimate, made in a fraction of a second;
a machine that stalls now and then (a busy host) breaks real time beyond what a
fraction of a second shows, so the run itself is checked cycle by cycle afterwards.
"""

from __future__ import annotations

import math
import statistics
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

import can

from gateway.canbus.codec import decode
from gateway.core.stepper import Step
from gateway.daemon.builder import build
from gateway.files.config import GatewayConfig
from gateway.tools.demo.timeline import Timeline

#: a cycle's cost and wake-up may take this fraction of its period at most: 1 / HEADROOM
HEADROOM = 2.0
#: cycles of the calibration (2 s of the scenario at 100 Hz)
CYCLES = 200
#: sleeps of the wake-up measurement, and how long each asks for (s)
SLEEPS = 200
SLEEP_S = 0.001


@dataclass(frozen=True)
class Calibration:
    """The measured cost of one demo cycle and the speed it allows."""

    cycles: int
    cost_s: float  # median wall time of one cycle
    wake_s: float  # 99th percentile of how late a sleep of SLEEP_S ended
    period_s: float  # the scenario's cycle period

    @property
    def max_speed(self) -> float:
        """The highest ``--speed`` whose cycles leave the loop its headroom."""
        need = HEADROOM * (self.cost_s + self.wake_s)
        return self.period_s / need if need > 0 else math.inf

    def holds(self, speed: float) -> bool:
        return speed <= self.max_speed

    def suggest(self) -> float:
        """A round speed at or below :attr:`max_speed` (at least 0.1)."""
        top = self.max_speed
        if top >= 2:
            return float(math.floor(top))
        return max(0.1, math.floor(top * 10) / 10)

    def words(self) -> str:
        return (
            f"A demo cycle costs about {self.cost_s * 1e3:.2f} ms on this machine now (the "
            f"median of {self.cycles} calibration cycles) and a sleeping thread wakes up "
            f"{self.wake_s * 1e3:.2f} ms late (99th percentile of {SLEEPS} sleeps), so it holds "
            f"about {self.max_speed:.2g}x."
        )

    def statement(self, speed: float) -> str:
        """What the run is about to do, said before it starts (every run)."""
        verdict = "within it" if self.holds(speed) else "ABOVE it"
        return (
            f"calibration: the fastest speed this machine held in {self.cycles} cycles is about "
            f"{self.max_speed:.2g}x (a cycle {self.cost_s * 1e3:.2f} ms, a wake-up "
            f"{self.wake_s * 1e3:.2f} ms late); playing at {speed:g}x, {verdict}."
        )

    def warning(self, speed: float) -> str | None:
        """A warning for a ``--speed`` this machine cannot hold, else None."""
        if self.holds(speed):
            return None
        return (
            f"--speed {speed:g} asks for a cycle every {self.period_s / speed * 1e3:.2f} ms of "
            f"real time. {self.words()} Expect deadlines skipped and stale frames; the "
            f"summary will say for how many cycles (--speed {self.suggest():g} or lower "
            "should hold)."
        )


def calibrate(
    config: GatewayConfig,
    frames: Sequence[tuple[can.Message, float]],
    origin: float,
    cycles: int = CYCLES,
    mode: str | None = None,
) -> Calibration:
    """Time ``cycles`` demo cycles on ``frames`` (in time order, from ``origin``)."""
    channel = f"{config.bus.channel}-calibration-{uuid.uuid4().hex[:8]}"
    gw = build(config.with_bus(interface="virtual", channel=channel), mode=mode)
    period = gw.settings.period_s
    stepper = gw.stepper(origin)
    timeline = Timeline(gw, cycles)
    outputs = {
        gw.db.get_message_by_name(v.output.message).frame_id: gw.db.get_message_by_name(
            v.output.message
        )
        for v in gw.config.variables
    }
    # one node for the sensors and the listener, as the live run has (its bench node)
    sensors = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    listener = sensors
    bus = gw.open_bus()
    costs = []
    i = 0
    try:
        for k in range(cycles):
            deadline = origin + (k + 1) * period
            batch = []
            while i < len(frames) and frames[i][1] < deadline:
                batch.append(frames[i])
                i += 1
            t_in = batch[-1][1] if batch else deadline - period / 2
            start = time.perf_counter()
            for msg, _ in batch:
                sensors.send(msg)
            stepped: list[Step] = []

            def sink(
                msg: can.Message, _t: float, into: list[Step] = stepped, t: float = t_in
            ) -> None:
                done = stepper.feed(msg, t)
                if done is not None:
                    into.append(done)

            bus.drain(sink)
            step = stepped[0] if stepped else stepper.close(deadline)
            if step is not None:
                timeline.record(step, stepper.pipeline)
                for frame in step.result.frames:
                    bus.send(frame, math.inf)
                if step.status_due:
                    status = stepper.status_frame()
                    if status is not None:
                        bus.send(status, math.inf)
            stepper.advance(deadline)
            heard = listener.recv(0)
            while heard is not None:
                message = outputs.get(heard.arbitration_id)
                if message is not None:
                    decode(message, heard.data)
                heard = listener.recv(0)
            costs.append(time.perf_counter() - start)
    finally:
        bus.shutdown()
        sensors.shutdown()
    return Calibration(cycles, statistics.median(costs) if costs else 0.0, wake_up(), period)


def wake_up(sleeps: int = SLEEPS, sleep_s: float = SLEEP_S) -> float:
    """The 99th percentile of how late ``sleeps`` sleeps of ``sleep_s`` end (s)."""
    late = []
    for _ in range(sleeps):
        start = time.perf_counter()
        time.sleep(sleep_s)
        late.append(max(0.0, time.perf_counter() - start - sleep_s))
    late.sort()
    return late[min(len(late) - 1, math.ceil(0.99 * len(late)) - 1)]
