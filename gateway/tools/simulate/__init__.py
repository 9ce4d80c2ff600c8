"""Fault-injection scenarios as CAN frames: ``quadvote simulate`` and a Python API.

    from gateway.tools.simulate import Simulation, load_scenario
    sim = Simulation(load_scenario("config/scenarios/paper.yaml"), config, db)
    for msg, t in sim.frames():        # time order; msg.timestamp == t
        ...
    for k, t, frames, truth in sim.cycles():   # per cycle, with the ground truth rows
        ...

:func:`write_simulation` writes the log and its ground truth beside it (formats in
docs/replay.md).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gateway.tools.simulate.engine import TRUTH_COLUMNS, Simulation, TruthRow, truth_line
from gateway.tools.simulate.spec import ScenarioSpec, load_scenario, parse_scenario


def truth_paths(out: str | Path) -> tuple[Path, Path]:
    """(ground-truth CSV, fault list JSON) beside the log ``out``."""
    p = Path(out)
    stem = p.with_suffix("")
    return stem.with_name(stem.name + ".truth.csv"), stem.with_name(stem.name + ".faults.json")


def write_simulation(
    sim: Simulation,
    out: str | Path,
    fmt: str,
    truth: bool = True,
    progress: Callable[[int], None] | None = None,
) -> int:
    """The log (``fmt`` blf, asc or log) and, with ``truth``, its ground truth; returns the
    number of frames. Every file appears complete or not at all. ``progress(cycles)``:
    the cycles written so far, every 256 cycles and at the end."""
    import contextlib
    import heapq

    from gateway.files.logs.write import LogWriter, atomic_output
    from gateway.tools.simulate.buses import log_channel

    csv_path, json_path = truth_paths(out)
    # redundant buses: each bus's frames on its log channel (BLF/ASC number, candump name)
    channels = {b.name: log_channel(b, fmt) for b in sim.config.buses} if sim.fanout else {}
    with contextlib.ExitStack() as stack:
        log = stack.enter_context(LogWriter(out, fmt, start=sim.spec.start_s))
        table = stack.enter_context(atomic_output(csv_path)) if truth else None
        if table is not None:
            table.write(",".join(TRUTH_COLUMNS) + "\n")
        heap: list[Any] = []
        seq = 0
        for k, tk, frames, rows in sim.cycles():
            if progress is not None and k % 256 == 0:
                progress(k)
            now = sim.spec.start_s + tk + sim.spec.phase_s
            for frame, t in frames:
                heapq.heappush(heap, (t, seq, frame))
                seq += 1
            while heap and heap[0][0] <= now:
                t, _, frame = heapq.heappop(heap)
                if channels:
                    frame.channel = channels[frame.channel]
                log.write(frame, t)
            if table is not None:
                table.write("".join(truth_line(r) for r in rows))
        while heap:
            t, _, frame = heapq.heappop(heap)
            if channels:
                frame.channel = channels[frame.channel]
            log.write(frame, t)
        if progress is not None:
            progress(sim.n_cycles)
        if truth:
            doc = {
                "scenario": sim.spec.source,
                "rate_hz": sim.rate_hz,
                "cycles": sim.n_cycles,
                "start_s": sim.spec.start_s,
                "phase_s": sim.spec.phase_s,
                "seed": sim.spec.seed,
                "faults": sim.fault_intervals(),
                "resets": sim.reset_list(),
            }
            with atomic_output(json_path) as f:
                json.dump(doc, f, indent=1)
                f.write("\n")
        return log.frames


__all__ = [
    "TRUTH_COLUMNS",
    "ScenarioSpec",
    "Simulation",
    "TruthRow",
    "load_scenario",
    "parse_scenario",
    "truth_paths",
    "write_simulation",
]
