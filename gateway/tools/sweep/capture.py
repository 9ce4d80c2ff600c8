"""One log through the gateway's decode and stepping core: the swept variable's inputs.

This is the daemon's and replay's own path (:class:`gateway.core.pipeline.Pipeline` and
:class:`gateway.core.stepper.Stepper`, in log time): frames are decoded into the sample
table, slots close at their deadlines or on the frame completing the cycle, sensors
time out, Resets are taken. What differs is the stage a step runs: instead of
stepping the config's bank, it keeps the swept variable's bank inputs
(:meth:`Pipeline.inputs`) for the cycle. Those inputs are all a voter lane ever sees,
so a bank of any width stepped on them later gives what the daemon would have
voted with each parameter set, and the log is decoded once however many blocks of
sets are stepped on it.

The slot grid starts half a period before the first frame, as in ``quadvote
replay``, and the last slot closed is the last frame's. A pause longer than
``max_gap`` is crossed in constant time as the replay crosses it
(:meth:`gateway.core.stepper.Stepper.cross`): no rows for it, and the row after it
is where the bank starts from power-on (:attr:`Inputs.power_on`) unless the state is
carried. Memory: 45 bytes per cycle (16 MB for an hour at 100 Hz).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gateway.core.pipeline import Pipeline, StepResult
from gateway.core.stepper import Gap, Stepper, max_gap_default
from gateway.errors import InputError
from gateway.files.config.buses import log_channel_map
from gateway.files.logs import read_logs

#: rows added to the capture arrays at a time
_GROW = 1 << 16


@dataclass
class Inputs:
    """The swept variable's bank inputs, one row per step of the stepping core."""

    slot: np.ndarray  # (n,) int64: the step's slot on the grid
    values: np.ndarray  # (n, 4) float64
    valid: np.ndarray  # (n, 4) bool
    reset: np.ndarray  # (n,) bool
    origin: float  # log time of the grid's start (half a period before the first frame)
    period: float
    first_t: float  # log time of the first frame
    log: dict[str, Any] = field(default_factory=dict)  # the log's report (gateway.files.logs)
    pipeline: dict[str, int] = field(default_factory=dict)  # the pipeline's counters
    warnings: list[str] = field(default_factory=list)
    #: the rows the bank starts from power-on at (the first step after each gap crossed)
    power_on: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    gaps: list[dict[str, Any]] = field(default_factory=list)  # start (log time), length_s, row

    @property
    def steps(self) -> int:
        return int(self.slot.shape[0])


def capture(
    gateway: Any,
    log: str | Path,
    variable: str,
    *,
    channel: str | None = None,
    start: float | None = None,
    stop: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    max_gap: float | None = None,
    carry_state: bool = False,
    columnar: bool = True,
) -> Inputs:
    """Step ``log`` through ``gateway`` (a :class:`gateway.daemon.builder.Gateway`: its config,
    DBC and stepping settings; a fresh pipeline is built for the log) and keep the
    inputs of ``variable``. ``progress(bytes_read, size)`` is called every 4 096 frames.
    ``max_gap`` (default :func:`max_gap_default`), ``carry_state``: gaps, as the replay.
    ``columnar``: on the replay's columnar path (gateway/tools/replay_columnar.py) when
    it can take the config, as the replay does; False: frame by frame."""
    config, settings = gateway.config, gateway.settings
    names = [v.name for v in config.variables]
    v = names.index(variable)
    pipeline = Pipeline(config, gateway.db)
    buses = log_channel_map(config.buses)  # redundant buses: each log channel to its bus
    logs = read_logs([log], channel=channel, start=start, stop=stop, buses=buses)
    period = settings.period_s

    cap = _Rows()
    stepper: Stepper | None = None

    def stage(t: float) -> StepResult:
        values, valid, reset = pipeline.inputs(t)
        assert stepper is not None
        cap.add(stepper.slot, values[v], valid[v], bool(reset[v]))
        return StepResult(None, [], [], reset)

    gaps: list[dict[str, Any]] = []

    def on_gap(gap: Gap) -> None:
        gaps.append({"start": gap.start, "length_s": gap.length_s, "row": cap.n})

    limit = max_gap_default(config) if max_gap is None else max_gap
    from gateway.tools import replay_columnar

    if columnar and replay_columnar.why_not_columnar(gateway, logs, pipeline) is None:
        src = replay_columnar.bulk_source(logs)
        origin: list[float] = []

        def begin(t0: float) -> Stepper:
            nonlocal stepper
            origin.append(t0 - period / 2)
            stepper = Stepper(pipeline, settings, t0 - period / 2, stage=stage)
            return stepper

        def told(_n: int) -> None:
            if progress is not None:
                progress(src.bytes_read(), src.size)

        feed = replay_columnar.ColumnarFeed(pipeline)
        replay_columnar.drive(feed, src, begin, _nothing, progress=told, max_gap=limit,
                              carry=carry_state, on_gap=on_gap)  # fmt: skip
        if progress is not None:
            progress(src.size, src.size)
        first_t = origin[0] + period / 2
        assert stepper is not None
    else:
        frames = iter(logs)
        try:
            first = next(frames)
        except StopIteration:  # pragma: no cover - read_logs refuses an empty log
            raise InputError(f"{log}: the log holds no frames") from None
        first_t = first[1]
        stepper = Stepper(pipeline, settings, first_t - period / 2, stage=stage)
        counted = _counted(itertools.chain([first], frames), progress, logs)
        for _ in stepper.run(counted, max_gap=limit, carry=carry_state, on_gap=on_gap):
            pass
    for _ in stepper.advance_to(stepper.deadline):  # the last frame's slot
        pass
    warnings = logs.warnings()
    if gaps:
        longest = max(g["length_s"] for g in gaps)
        state = "the voter state carried" if carry_state else "the bank from power-on after each"
        warnings.append(
            f"{log}: {len(gaps)} gaps longer than {limit:g} s crossed "
            f"(the longest {longest:.3f} s; {state})"
        )
    out = cap.arrays()
    report = logs.reports[0].as_dict()
    return Inputs(
        slot=out[0],
        values=out[1],
        valid=out[2],
        reset=out[3],
        origin=first_t - period / 2,
        period=period,
        first_t=first_t,
        log=report,
        pipeline=pipeline.stats.as_dict(),
        warnings=warnings,
        power_on=np.array([] if carry_state else [g["row"] for g in gaps], dtype=np.int64),
        gaps=gaps,
    )


def _nothing(_step: Any) -> None:
    """The steps' results: the stage has kept what the capture needs."""


#: frames between two progress reports
_EVERY = 4096


def _counted(frames: Any, progress: Callable[[int, int], None] | None, logs: Any) -> Any:
    if progress is None:
        yield from frames
        return
    n = 0
    for item in frames:
        yield item
        n += 1
        if n == _EVERY:
            progress(logs.bytes_read(), logs.size)
            n = 0
    progress(logs.size, logs.size)


class _Rows:
    """Growing arrays of captured rows (no per-row allocation)."""

    def __init__(self) -> None:
        self.n = 0
        self._alloc(_GROW)

    def _alloc(self, size: int) -> None:
        self.slot = np.zeros(size, dtype=np.int64)
        self.values = np.zeros((size, 4))
        self.valid = np.zeros((size, 4), dtype=bool)
        self.reset = np.zeros(size, dtype=bool)

    def add(self, slot: int, values: np.ndarray, valid: np.ndarray, reset: bool) -> None:
        n = self.n
        if n == self.slot.shape[0]:
            old = (self.slot, self.values, self.valid, self.reset)
            self._alloc(2 * n)
            self.slot[:n], self.values[:n], self.valid[:n], self.reset[:n] = old
        self.slot[n] = slot
        self.values[n] = values
        self.valid[n] = valid
        self.reset[n] = reset
        self.n = n + 1

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = self.n
        return (
            self.slot[:n].copy(),
            self.values[:n].copy(),
            self.valid[:n].copy(),
            self.reset[:n].copy(),
        )


__all__ = ["Inputs", "capture"]
