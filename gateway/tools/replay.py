"""Replaying recorded logs through the gateway: the daemon's own path, in log time.

The frames of the logs (:mod:`gateway.files.logs`, merged in time order) go through the
very same decode, stepping core (:class:`gateway.core.stepper.Stepper`), bank step and
encode as ``quadvote run``, but time is the log's: :meth:`Stepper.run` closes each
slot when a frame at or after its deadline is read, and nothing ever sleeps or reads
a clock. Two replays of one log are byte-identical.

The slot grid starts half a period before the first frame replayed (the first after
``--start``), so
that a periodic log's frames fall in the middle of their slots, away from the
deadlines; slots keep running through gaps, and the last slot closed is the one of
the last frame.

Outputs, in OUTDIR, named after the (first) log's stem (docs/replay.md):

* ``STEM.FORMAT`` the output log: the input frames and the voted and status frames,
  interleaved at their times (output frames at their step's time, marked Tx);
* ``STEM.VARIABLE.csv`` per variable, one row per step, the columns of ``quadvote vote``;
* ``STEM.events.jsonl`` the fault events, one JSON object a line;
* ``STEM.summary.json`` the summary, also printed.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from gateway.errors import InputError
from gateway.files.csvio import OUTPUT_HEADER, RowFormatter
from gateway.files.logs import LogSet
from gateway.files.logs.write import (
    WRITE_FORMATS,
    LogWriter,
    atomic_output,
    output_dir,
    refuse_inputs,
)
from gateway.files.record import utc_now

#: how many frames between two updates of the progress bar
PROGRESS_EVERY = 20_000


@dataclass
class ReplaySummary:
    """What a replay saw and did (``STEM.summary.json``)."""

    logs: list[dict[str, Any]]
    config: str
    mode: str
    rate_hz: float
    origin: float  # log time of the first frame (the zero of every t written)
    start_utc: str | None  # the same as a date, when the log is dated
    cycles: int = 0
    frames_in: int = 0
    frames_out: int = 0
    frames_per_id: dict[str, int] = field(default_factory=dict)
    unknown_ids: dict[str, int] = field(default_factory=dict)
    pipeline: dict[str, int] = field(default_factory=dict)
    decode: dict[str, str] = field(default_factory=dict)  # input message -> fast | cantools
    stepping: dict[str, Any] = field(default_factory=dict)
    never_seen: list[str] = field(default_factory=list)
    events: int = 0
    quality_below_4_s: dict[str, float] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """The summary as a person reads it."""
        p = self.pipeline
        out = [
            f"replayed {', '.join(r['path'] for r in self.logs)} through {self.config} "
            f"({self.mode} mode, {self.rate_hz:g} Hz)",
            f"  {self.cycles} cycles, {self.frames_in} frames in, {self.frames_out} frames out, "
            f"{self.events} fault events",
            f"  rejected frames: {p.get('bad_length', 0)} wrong length, "
            f"{p.get('undecodable', 0)} undecodable, {p.get('remote', 0)} remote; "
            f"{p.get('error_frames', 0)} error frames, {p.get('timeouts', 0)} lane-cycles "
            "timed out",
        ]
        if self.unknown_ids:
            top = sorted(self.unknown_ids.items(), key=lambda kv: -kv[1])[:8]
            more = len(self.unknown_ids) - len(top)
            out.append(
                f"  {sum(self.unknown_ids.values())} frames of {len(self.unknown_ids)} ids the "
                "config does not use: "
                + ", ".join(f"{k} ({n})" for k, n in top)
                + (f" and {more} more" if more else "")
            )
        slow = [k for k, v in self.decode.items() if v != "fast"]
        if slow:
            out.append(
                f"  input decode: {len(slow)} of {len(self.decode)} input messages through "
                f"cantools' decode (not on the fast path): {', '.join(slow)}"
            )
        below = {k: v for k, v in self.quality_below_4_s.items() if v > 0}
        if below:
            out.append(
                "  time at quality below 4: "
                + ", ".join(f"{k} {v:.2f} s" for k, v in below.items())
            )
        out += [f"warning: {w}" for w in self.warnings]
        return out

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _id_name(arbitration_id: int, extended: bool) -> str:
    return f"0x{arbitration_id:08X}" if extended else f"0x{arbitration_id:03X}"


def output_stem(logs: Sequence[str | Path]) -> str:
    """The name the outputs take: the first log's name without its suffixes."""
    name = Path(logs[0]).name
    for suffix in reversed(Path(name).suffixes):
        if suffix.lower() in (".gz", ".asc", ".blf", ".log", ".trc", ".csv", ".mf4"):
            name = name[: -len(suffix)]
    return name or "replay"


def _utc(t: float) -> str | None:
    """The log time ``t`` as a UTC date, None when it is not one: before 1990 (a log of
    relative times) or beyond what a date can be (year 9999: a corrupt time stamp)."""
    if not t >= 631152000:
        return None
    try:
        return datetime.fromtimestamp(t, timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    except (ValueError, OverflowError, OSError):
        return None


class _Progress:
    """A tqdm bar over frames on stderr, off when stderr is not a terminal."""

    def __init__(self, enabled: bool | None) -> None:
        self.bar: Any = None
        if enabled is False:
            return
        import sys

        if enabled is None and not sys.stderr.isatty():
            return
        try:
            from tqdm import tqdm  # type: ignore[import-untyped]
        except ImportError:  # pragma: no cover - tqdm is a dependency
            return
        self.bar = tqdm(unit=" frames", unit_scale=True, file=sys.stderr, leave=False)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def replay(
    gateway: Any,
    logs: LogSet,
    outdir: str | Path,
    *,
    log_names: Sequence[str | Path],
    fmt: str | None = None,
    record: Any = None,
    progress: bool | None = None,
    trace: Any = None,
) -> ReplaySummary:
    """Replay ``logs`` through ``gateway`` (a :class:`gateway.daemon.builder.Gateway`) into OUTDIR.

    ``fmt``: the output log's format (default: the first log's, candump for formats
    quadvote does not write). ``record``: an open :class:`gateway.files.record.Record` to append
    the fault events to, stamped with the log's time and file name. ``trace``: a
    :class:`gateway.tools.plot.InputTrace` that keeps the decoded inputs of every step.
    """
    from gateway.core.stepper import Stepper

    config, pipeline, settings = gateway.config, gateway.pipeline, gateway.settings
    out = output_dir(outdir)
    first_fmt = logs.sources[0].format
    fmt = fmt or (first_fmt if first_fmt in WRITE_FORMATS else "log")
    stem = output_stem(log_names)
    names = [v.name for v in config.variables]
    paths = {
        "log": out / f"{stem}{WRITE_FORMATS[fmt]}",
        "events": out / f"{stem}.events.jsonl",
        "summary": out / f"{stem}.summary.json",
        **{f"csv:{n}": out / f"{stem}.{n}.csv" for n in names},
    }
    record_file = getattr(record, "path", None)
    refuse_inputs(paths.values(), [*log_names, *config.files, record_file])
    origin = logs.origin
    period = settings.period_s
    summary = ReplaySummary(
        logs=[],
        config=config.source,
        mode=settings.mode,
        rate_hz=settings.rate_hz,
        origin=origin,
        start_utc=_utc(origin),
    )
    known = {  # the input and Reset ids, as id | 0x80000000 for an extended one
        f["can_id"] | (0x80000000 if f["extended"] else 0) for f in pipeline.can_filters()
    }
    per_id: Counter[int] = Counter()
    out_channel: list[Any] = [None]
    detail = ", ".join(Path(p).name for p in log_names)
    bar = _Progress(progress)

    with contextlib.ExitStack() as stack:
        writer = stack.enter_context(LogWriter(paths["log"], fmt, start=origin))
        events_f = stack.enter_context(atomic_output(paths["events"]))
        csvs = [stack.enter_context(atomic_output(paths[f"csv:{n}"])) for n in names]
        for f in csvs:
            f.write(OUTPUT_HEADER)

        rows = RowFormatter()

        def on_step(step: Any) -> None:
            t = step.t
            result = step.result
            channel = out_channel[0]
            for frame in result.frames:
                frame.channel = channel
                frame.is_rx = False
                writer.write(frame, t)
            if step.status_due:  # the status frame and the E2E status frame's next page
                for status in stepper.status_frames():
                    status.channel = channel
                    status.is_rx = False
                    writer.write(status, t)
            rel = t - origin
            o = result.output
            if trace is not None:
                trace.add(rel, pipeline.values)
            for f, line in zip(csvs, rows.rows(rel, o), strict=True):
                f.write(line)
            if result.events:
                summary.events += len(result.events)
                events_f.write("".join(_event_line(e, rel, t) for e in result.events))
                if record is not None:
                    record.append(result.events, wall=_utc(t) or utc_now(), detail=detail)

        # the stepping core's run(), inlined so that each input frame is written after the
        # steps of the slots it closes and before the step it completes: the output log is
        # in time order without buffering
        stepper: Any = None
        n = 0
        write = writer.write
        for msg, t in logs:
            key = msg.arbitration_id | 0x80000000 if msg.is_extended_id else msg.arbitration_id
            per_id[key] += 1
            if stepper is None:
                # the slot grid: half a period before the first frame replayed (after --start)
                stepper = Stepper(pipeline, settings, t - period / 2)
            elif t >= stepper.deadline:
                for step in stepper.advance_to(t):
                    on_step(step)
            if out_channel[0] is None and key in known:
                out_channel[0] = msg.channel
            write(msg, t)
            step = stepper.feed(msg, t)
            if step is not None:
                on_step(step)
            n += 1
            if n % PROGRESS_EVERY == 0:
                bar.update(PROGRESS_EVERY)
        if stepper is None:  # pragma: no cover - read_logs refuses an empty log
            raise InputError(f"{log_names[0]}: the log holds no frames")
        for step in stepper.advance_to(stepper.deadline):  # the last frame's slot
            on_step(step)
        bar.update(n % PROGRESS_EVERY)
        summary.frames_in = n
        bar.close()
        summary.frames_out = writer.frames - summary.frames_in
        summary.cycles = stepper.stats.steps
        summary.logs = [r.as_dict() for r in logs.reports]
        summary.frames_per_id = {
            _id_name(k & 0x1FFFFFFF, bool(k & 0x80000000)): n for k, n in sorted(per_id.items())
        }
        summary.unknown_ids = {
            _id_name(k & 0x1FFFFFFF, bool(k & 0x80000000)): n
            for k, n in sorted(per_id.items())
            if k not in known
        }
        summary.pipeline = pipeline.stats.as_dict()
        summary.decode = pipeline.decode_paths
        summary.stepping = stepper.stats.counters()
        summary.quality_below_4_s = stepper.quality_below_4_s()
        summary.never_seen = never_seen(pipeline)
        summary.warnings = logs.warnings()
        if summary.never_seen:
            summary.warnings.append(
                "sensors never seen in the log: " + ", ".join(summary.never_seen)
            )
        summary.outputs = {k: str(v) for k, v in paths.items()}
        with atomic_output(paths["summary"]) as f:
            json.dump(summary.as_dict(), f, indent=1, default=_json_default)
            f.write("\n")
    return summary


def _event_line(e: Any, rel: float, t: float) -> str:
    return (
        json.dumps(
            {
                "t": rel,
                "log_time": t,
                "variable": e.variable,
                "signal": e.signal,
                "kind": e.kind,
                "state": e.state,
            }
        )
        + "\n"
    )


def never_seen(pipeline: Any) -> list[str]:
    """'VARIABLE lane N (MESSAGE)' for every configured sensor that sent no usable frame."""
    out = []
    for v, var in enumerate(pipeline.config.variables):
        for i, sensor in enumerate(var.sensors):
            if not math.isfinite(float(pipeline.t_last[v, i])):
                out.append(f"{var.name} lane {i + 1} ({sensor.message})")
    return out


def _json_default(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Counter):
        return dict(x)
    return str(x)
