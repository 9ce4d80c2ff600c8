"""A built gateway driven by the stepping core on virtual time: the tests of behaviour.

Sensor frames are encoded through the config's DBC (the demo's own
:class:`~gateway.canbus.codec.InputEncoder`), stamped with virtual times (cycle k's
frames at ``(k + phase) * period``) and handed to :meth:`Stepper.run`: no bus,
no thread, no wall clock, so every run of a test is the same run, on any
machine under any load.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import can
import numpy as np

from gateway.canbus.codec import InputEncoder, decode
from gateway.core.pipeline import Pipeline
from gateway.core.stepper import Step, Stepper
from gateway.daemon.builder import Gateway, build
from gateway.files.config import GatewayConfig
from kit.built import Built
from kit.configs import demo_config

#: four agreeing sensors, all valid: the paper's section 4 initial values
STEADY: tuple[list[float], list[bool]] = ([3.4, 3.2, 3.0, 2.9], [True, True, True, True])

#: one cycle of one variable's sensors: (values[4], validities[4]), or None: nothing sent
Row = tuple[Sequence[float], Sequence[bool]] | None

#: frames of one cycle leave this far apart (a sensor burst is not one instant)
FRAME_SPACING_S = 10e-6


class VirtualGateway(Built):
    """The gateway of ``config`` (default: the embedded demo) on virtual time."""

    def __init__(
        self, config: GatewayConfig | None = None, mode: str | None = None, origin: float = 0.0
    ) -> None:
        self.gw: Gateway = build(config or demo_config(), mode=mode)
        self.stepper: Stepper = self.gw.stepper(origin)
        self.encoder = InputEncoder(self.gw.config, self.gw.db)
        self.origin = origin
        self.period = self.gw.settings.period_s
        self.cycle = 0  # the next cycle play() sends
        self.steps: list[Step] = []
        self.sent: list[can.Message] = []  # what the gateway sent: outputs and status frames
        self.status_frames: list[can.Message] = []
        self.health_frames: list[can.Message] = []
        self.e2e_pages: list[can.Message] = []  # the E2E status frames sent

    @property
    def pipeline(self) -> Pipeline:
        return self.stepper.pipeline

    def t_of(self, cycle: float) -> float:
        """The virtual time ``cycle`` periods after the origin."""
        return self.origin + cycle * self.period

    def frames(
        self, row: Row, t: float, variables: Sequence[int] | None = None
    ) -> list[tuple[can.Message, float]]:
        """The sensor frames of ``row`` for ``variables`` (default all), from ``t`` on."""
        if row is None:
            return []
        out = []
        for v in range(len(self.config.variables)) if variables is None else variables:
            for frame in self.encoder.encode(v, row[0], row[1]):
                out.append((frame, t + len(out) * FRAME_SPACING_S))
        return out

    def play(
        self,
        rows: Iterable[Row],
        phase: float = 0.3,
        extra: dict[int, list[can.Message]] | None = None,
    ) -> list[Step]:
        """One row per cycle from :attr:`cycle` on, its frames at ``phase`` of the period
        (``extra[i]``: frames sent right after the i-th row's); every cycle's slot is
        closed at its deadline. Returns the steps taken."""
        start = self.cycle
        rows = list(rows)
        extra = extra or {}

        def timed() -> Iterator[tuple[can.Message, float]]:
            for i, row in enumerate(rows):
                t = self.t_of(start + i + phase)
                frames = self.frames(row, t)
                yield from frames
                t_extra = t + (len(frames) + 1) * FRAME_SPACING_S
                yield from (
                    (m, t_extra + j * FRAME_SPACING_S) for j, m in enumerate(extra.get(i, []))
                )

        self.cycle = start + len(rows)
        return self.feed(timed(), until=self.t_of(self.cycle))

    def feed(
        self, frames: Iterable[tuple[can.Message, float]], until: float | None = None
    ) -> list[Step]:
        """``(frame, t)`` pairs through the stepping core; the steps they gave."""
        steps = []
        for step in self.stepper.run(frames, until):
            steps.append(step)
            self.sent.extend(step.result.frames)
            if step.status_due:  # built right after its step, as the live loop does
                # the heartbeat, the health frame, the E2E status frame's next page
                frames = self.stepper.status_frames()
                self.sent.extend(frames)
                heartbeat, health = self._status_ids()
                for frame in frames:
                    if frame.arbitration_id == heartbeat:
                        self.status_frames.append(frame)
                    elif frame.arbitration_id == health:
                        self.health_frames.append(frame)
                    else:
                        self.e2e_pages.append(frame)
        self.steps.extend(steps)
        return steps

    def wait(self, cycles: int) -> list[Step]:
        """``cycles`` periods with nothing on the bus."""
        return self.play([None] * cycles)

    # -- what a receiver on the bus would decode ------------------------------------------
    def outputs(self, steps: Iterable[Step] | None = None, variable: int = 0) -> list[dict]:
        """The decoded output frames of one variable, one per step."""
        chosen = self.steps if steps is None else steps
        return self.decode((f for s in chosen for f in s.result.frames), variable)

    def status(self) -> list[dict]:
        """The decoded status frames, in the order they were sent."""
        assert self.config.status is not None
        msg = self.db.get_message_by_name(self.config.status.message)
        return [decode(msg, bytes(f.data)) for f in self.status_frames]

    def health(self) -> list[dict]:
        """The decoded health frames (the second status message), in the order sent."""
        assert self.config.health is not None
        msg = self.db.get_message_by_name(self.config.health.message)
        return [decode(msg, bytes(f.data)) for f in self.health_frames]

    def _status_ids(self) -> tuple[int | None, int | None]:
        ids = []
        for st in (self.config.status, self.config.health):
            ids.append(None if st is None else self.db.get_message_by_name(st.message).frame_id)
        return ids[0], ids[1]


def valid_at(pipeline: Pipeline, t: float) -> np.ndarray:
    """The input validities a step at ``t`` would vote: each lane's own, 0 once timed out."""
    return pipeline.validity & ((t - pipeline.t_last) <= pipeline.timeout)
