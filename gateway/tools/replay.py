"""Replaying recorded logs through the gateway: the daemon's own path, in log time.

The frames of the logs (:mod:`gateway.files.logs`, merged in time order) go through the
very same decode, stepping core (:class:`gateway.core.stepper.Stepper`), bank step and
encode as ``quadvote run``, but time is the log's: :meth:`Stepper.run` closes each
slot when a frame at or after its deadline is read, and nothing ever sleeps or reads
a clock. Two replays of one log are byte-identical.

The slot grid starts half a period before the first frame replayed (the first after
``--start``), so
that a periodic log's frames fall in the middle of their slots, away from the
deadlines; slots keep running through short pauses, and the last slot closed is the
one of the last frame. A pause longer than ``max_gap`` (default
:func:`gateway.core.stepper.max_gap_default`) is a *gap*: the grid jumps across it in
constant time (:meth:`Stepper.cross`), the voter from power-on unless the state is
carried, and the gap is reported, never filled with timed-out rows.

Resets on cue (``--reset-at``) are local requests at log times, decided by the
Reset gate at the first step at or after each (:class:`gateway.core.reset.ResetSchedule`),
as ``quadvote reset`` is live. Input frames with the ids of the gateway's own output,
status and health frames (a capture of a bench that ran the gateway, or a replay's
output log) are left out of the output log and counted, unless kept.

Outputs, in OUTDIR, named after the (first) log's stem (docs/replay.md):

* ``STEM.FORMAT`` the output log: the input frames and the voted and status frames,
  interleaved at their times (output frames at their step's time, marked Tx);
* ``STEM.VARIABLE.csv`` per variable, one row per step: the output columns of ``quadvote
  vote``, then the inputs the voter saw, named as ``quadvote vote``'s input columns;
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

import numpy as np

from gateway.errors import InputError
from gateway.files.csvio import OUTPUT_COLUMNS, REPLAY_INPUT_COLUMNS, InputFormatter, RowFormatter
from gateway.files.logs import LogSet
from gateway.files.logs.write import (
    WRITE_FORMATS,
    LogWriter,
    atomic_output,
    output_dir,
    refuse_inputs,
)
from gateway.files.record import utc_now
from gateway.tools.progress import Progress

#: how many frames between two looks at the bytes read (the bar redraws every 0.25 s)
PROGRESS_EVERY = 512
#: the header of a replay's per-variable CSV: the output columns, then the inputs
CSV_HEADER = ",".join((*OUTPUT_COLUMNS, *REPLAY_INPUT_COLUMNS)) + "\n"


@dataclass(frozen=True)
class ReplayOptions:
    """What a replay does beyond the gateway's own path (docs/replay.md).

    ``max_gap``: a pause of the log longer than this (s) is a gap, crossed in constant
    time (None: :func:`gateway.core.stepper.max_gap_default`; ``math.inf``: never);
    ``carry_state``: the voter state goes on across a gap (default: power-on);
    ``reset_at``: log times (s from the first frame) of Resets applied through the
    Reset gate, for ``reset_variables`` (None: every one the local source may reset);
    ``keep_own_frames``: input frames with the gateway's own output ids stay in the
    output log (default: left out and counted).
    """

    max_gap: float | None = None
    carry_state: bool = False
    reset_at: tuple[float, ...] = ()
    reset_variables: tuple[str, ...] | None = None
    keep_own_frames: bool = False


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
    silent_variables: list[str] = field(default_factory=list)  # no sensor of it ever sent
    max_gap_s: float = math.inf
    gaps: list[dict[str, Any]] = field(default_factory=list)
    own_frames: dict[str, int] = field(default_factory=dict)  # input frames with our own ids
    own_frames_kept: bool = False
    resets: list[dict[str, Any]] = field(default_factory=list)  # the --reset-at cues, decided
    events: int = 0
    path: str = "per-frame"  # columnar, or per-frame and why (gateway/tools/replay_columnar.py)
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
        if self.gaps:
            longest = max(g["length_s"] for g in self.gaps)
            state = "the voter state carried" if self.gaps[0]["carried"] else "each a power-on"
            out.append(
                f"  {len(self.gaps)} gaps longer than {self.max_gap_s:g} s crossed ({state}; "
                f"the longest {_duration(longest)}, the first at t = {self.gaps[0]['t']:.3f} s)"
            )
        if self.own_frames:
            n = sum(self.own_frames.values())
            what = "kept in" if self.own_frames_kept else "left out of"
            out.append(
                f"  {n} input frames with the gateway's own output ids "
                f"({', '.join(self.own_frames)}) {what} the output log"
            )
        for r in self.resets:
            out.append(f"  reset at t = {r['t']:g} s: {r['answer']}")
        below = {k: v for k, v in self.quality_below_4_s.items() if v > 0}
        if below:
            out.append(
                "  time at quality below 4: "
                + ", ".join(f"{k} {v:.2f} s" for k, v in below.items())
            )
        readers = ", ".join(
            f"{Path(r['path']).name}: {r.get('reader', 'python-can')}" for r in self.logs
        )
        out.append(f"  replay path: {self.path}; read by {readers}")
        if self.outputs:
            out.append("  written: " + ", ".join(self.outputs.values()))
        out += [f"warning: {w}" for w in self.warnings]
        return out

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _duration(s: float) -> str:
    if s >= 86400:
        return f"{s / 86400:.1f} days"
    if s >= 3600:
        return f"{s / 3600:.1f} h"
    return f"{s:.3f} s"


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


def replay(
    gateway: Any,
    logs: LogSet,
    outdir: str | Path,
    *,
    log_names: Sequence[str | Path],
    fmt: str | None = None,
    record: Any = None,
    progress: bool | None = None,
    options: ReplayOptions | None = None,
    columnar: bool | None = None,
) -> ReplaySummary:
    """Replay ``logs`` through ``gateway`` (a :class:`gateway.daemon.builder.Gateway`) into OUTDIR.

    ``fmt``: the output log's format (default: the first log's, candump for formats
    quadvote does not write). ``record``: an open :class:`gateway.files.record.Record` to append
    the fault events to, stamped with the log's time and file name. ``options``: gaps,
    Resets on cue, the gateway's own frames (:class:`ReplayOptions`). ``columnar``: None
    takes the columnar path (gateway/tools/replay_columnar.py) when it can replay this
    config and these logs, False never, True insists (an error if it cannot); the
    summary says which path was taken, and why not the columnar one.
    """
    from gateway.core.reset import Cue, ResetSchedule
    from gateway.core.stepper import Gap, Stepper, max_gap_default

    opts = options or ReplayOptions()
    config, pipeline, settings = gateway.config, gateway.pipeline, gateway.settings
    names = [v.name for v in config.variables]
    unknown = [n for n in opts.reset_variables or () if n not in names]
    if unknown:
        raise InputError(f"--reset-variable: no variable {unknown[0]!r} ({', '.join(names)})")
    out = output_dir(outdir)
    first_fmt = logs.sources[0].format
    fmt = fmt or (first_fmt if first_fmt in WRITE_FORMATS else "log")
    stem = output_stem(log_names)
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
    max_gap = max_gap_default(config) if opts.max_gap is None else opts.max_gap
    summary = ReplaySummary(
        logs=[],
        config=config.source,
        mode=settings.mode,
        rate_hz=settings.rate_hz,
        origin=origin,
        start_utc=_utc(origin),
        max_gap_s=max_gap,
        own_frames_kept=opts.keep_own_frames,
    )
    known = {  # the input and Reset ids, as id | 0x80000000 for an extended one
        f["can_id"] | (0x80000000 if f["extended"] else 0) for f in pipeline.can_filters()
    }
    own = own_ids(config, gateway.db) - known
    keep_own = opts.keep_own_frames
    schedule = (
        ResetSchedule([Cue(origin + t, opts.reset_variables) for t in opts.reset_at])
        if opts.reset_at
        else None
    )
    per_id: Counter[int] = Counter()
    own_seen: Counter[int] = Counter()
    lanes_of = LaneChannels()
    out_channel: list[Any] = [None]
    detail = ", ".join(Path(p).name for p in log_names)
    bar = Progress(progress, logs.size, unit="B", desc="replay")

    with contextlib.ExitStack() as stack:
        writer = stack.enter_context(LogWriter(paths["log"], fmt, start=origin))
        events_f = stack.enter_context(atomic_output(paths["events"]))
        csvs = [stack.enter_context(atomic_output(paths[f"csv:{n}"])) for n in names]
        for f in csvs:
            f.write(CSV_HEADER)

        rows = RowFormatter()
        inputs_of = InputFormatter(input_decimals(config, gateway.db))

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
            rel = round(t - origin, 9)  # ns: the finest a log stamps, no float noise
            o = result.output
            seen = pipeline.last_inputs
            for f, line, tail in zip(csvs, rows.rows(rel, o), inputs_of.cells(seen), strict=True):
                f.write(line[:-1] + tail)
            each_step(step)

        def each_step(step: Any) -> None:
            """What a step writes besides its frames and CSV rows, at the step."""
            t = step.t
            result = step.result
            rel = round(t - origin, 9)
            if result.events:
                summary.events += len(result.events)
                events_f.write("".join(_event_line(e, rel, t) for e in result.events))
                if record is not None:
                    record.append(result.events, wall=_utc(t) or utc_now(), detail=detail)

        def on_gap(gap: Gap) -> None:
            rel = gap.start - origin
            item = {"t": rel, "log_time": gap.start, "length_s": gap.length_s,
                    "slots": gap.slots, "carried": gap.carried}  # fmt: skip
            summary.gaps.append(item)
            line = {"t": rel, "log_time": gap.start, "variable": None, "signal": None,
                    "kind": "gap", "state": "carried" if gap.carried else "power_on",
                    "length_s": gap.length_s, "slots": gap.slots}  # fmt: skip
            events_f.write(json.dumps(line) + "\n")

        # the stepping core's run(), inlined so that each input frame is written after the
        # steps of the slots it closes and before the step it completes: the output log is
        # in time order without buffering
        stepper: Any = None
        n = 0
        last = 0.0
        write = writer.write
        carry = opts.carry_state
        # -- the columnar path (gateway/tools/replay_columnar.py), when it takes this replay
        columnar_run = _columnar(gateway, logs, columnar, summary)
        finish: Any = None
        if columnar_run is not None:

            def begin(t0: float) -> Any:
                nonlocal stepper
                stepper = Stepper(pipeline, settings, t0 - period / 2, resets=schedule)
                return stepper

            from gateway.tools.replay_columnar import StepOutputs

            n, on_step, finish = columnar_run(
                gateway, logs, begin, on_step, on_gap, writer,
                counts=(per_id, own_seen, lanes_of, out_channel),
                known=known, own=own, keep_own=keep_own, max_gap=max_gap, carry=carry,
                progress=bar.to, later=StepOutputs(csvs, rows, inputs_of, origin, each_step),
            )  # fmt: skip
        for msg, t in logs if columnar_run is None else ():
            key = msg.arbitration_id | 0x80000000 if msg.is_extended_id else msg.arbitration_id
            per_id[key] += 1
            n += 1
            if n % PROGRESS_EVERY == 0:
                bar.to(logs.bytes_read())
            if key in own and not (msg.is_remote_frame or msg.is_error_frame):
                own_seen[key] += 1
                if not keep_own:
                    continue  # as if it were not in the log: no time, no output
            if stepper is None:
                # the slot grid: half a period before the first frame replayed (after --start)
                stepper = Stepper(pipeline, settings, t - period / 2, resets=schedule)
            elif t - last > max_gap:
                steps, gap = stepper.cross(last, t, carry=carry)
                for step in steps:
                    on_step(step)
                on_gap(gap)
            elif t >= stepper.deadline:
                for step in stepper.advance_to(t):
                    on_step(step)
            last = t
            if key in known:
                if out_channel[0] is None:
                    out_channel[0] = msg.channel
                lanes_of.see(key, msg.channel)
            write(msg, t)
            step = stepper.feed(msg, t)
            if step is not None:
                on_step(step)
        if stepper is None:  # read_logs refuses an empty log: these were all our own
            raise InputError(
                f"{log_names[0]}: the log holds no frames but the gateway's own outputs "
                "(--keep-own-frames replays them)"
            )
        for step in stepper.advance_to(stepper.deadline):  # the last frame's slot
            on_step(step)
        if finish is not None:
            finish()  # the columnar path's outputs not yet written
        bar.to(logs.size)
        bar.close()
        summary.frames_in = n
        summary.frames_out = writer.frames - (n - (0 if keep_own else sum(own_seen.values())))
        summary.cycles = stepper.stats.steps
        summary.logs = [r.as_dict() for r in logs.reports]
        summary.frames_per_id = {_key_name(k): n for k, n in sorted(per_id.items())}
        summary.unknown_ids = {
            _key_name(k): n for k, n in sorted(per_id.items()) if k not in known and k not in own
        }
        summary.own_frames = {_key_name(k): n for k, n in sorted(own_seen.items())}
        summary.pipeline = pipeline.stats.as_dict()
        summary.decode = pipeline.decode_paths
        summary.stepping = stepper.stats.counters()
        summary.quality_below_4_s = stepper.quality_below_4_s()
        summary.never_seen = never_seen(pipeline)
        summary.warnings = logs.warnings()
        summary.silent_variables = silent = silent_variables(pipeline)
        lanes = [s for s in summary.never_seen if s.split(" lane ")[0] not in silent]
        if silent:
            summary.warnings.append(
                "variables whose sensors never appear in the log: " + ", ".join(silent)
            )
        if lanes:
            summary.warnings.append("sensors never seen in the log: " + ", ".join(lanes))
        summary.warnings += lanes_of.warnings()
        if schedule is not None:
            summary.resets = [
                {"t": cue.t - origin, "answer": _answer_text(answer)}
                for cue, answer in schedule.answers
            ]
            late = [c.t - origin for c in schedule.left()]
            if late:
                summary.warnings.append(
                    "--reset-at after the last step, not applied: "
                    + ", ".join(f"{x:g} s" for x in late)
                )
        summary.outputs = {k: str(v) for k, v in paths.items()}
        with atomic_output(paths["summary"]) as f:
            json.dump(summary.as_dict(), f, indent=1, default=_json_default)
            f.write("\n")
    return summary


def _columnar(gateway: Any, logs: LogSet, wanted: bool | None, summary: ReplaySummary) -> Any:
    """The columnar runner when it takes this replay (None: the per-frame loop); the
    summary says which path and why."""
    from gateway.tools import replay_columnar

    if wanted is False:
        summary.path = "per-frame (asked for)"
        return None
    why = replay_columnar.why_not_columnar(gateway, logs)
    if why is not None:
        if wanted:
            raise InputError(f"the columnar path cannot replay this: {why}")
        summary.path = f"per-frame ({why})"
        return None
    summary.path = "columnar"
    return replay_columnar.run_columnar


def _key_name(key: int) -> str:
    return _id_name(key & 0x1FFFFFFF, bool(key & 0x80000000))


def _answer_text(answer: Any) -> str:
    """A local Reset's answer in one line: what was applied, what refused and why."""
    if answer.error:
        return f"not applied: {answer.error}"
    parts = [
        f"{name} applied" if ok else f"{name} refused ({reason})"
        for name, ok, reason in answer.decisions
    ]
    return ", ".join(parts) or "no variable"


def own_ids(config: Any, db: Any) -> set[int]:
    """The ids (| 0x80000000 when extended) of the frames the gateway sends: every output
    message, the status and health frames, the E2E status frame."""
    from gateway.canbus.dbc import find_message

    names = [v.output.message for v in config.variables]
    names += [st.message for st in config.status_messages]
    if config.e2e_status is not None:
        names.append(config.e2e_status.message)
    out = set()
    for name in names:
        m = find_message(db, name)
        if m is not None:
            out.add(m.frame_id | (0x80000000 if m.is_extended_frame else 0))
    return out


def input_decimals(config: Any, db: Any) -> list[list[int | None]]:
    """Per variable and lane, the decimals that write the value signal's resolution
    exactly (scale and offset), None for a float signal (written as the shortest repr)."""
    from gateway.canbus.dbc import find_message, find_signal

    out: list[list[int | None]] = []
    for var in config.variables:
        row: list[int | None] = []
        for sensor in var.sensors:
            m = find_message(db, sensor.message)
            sig = None if m is None else find_signal(m, sensor.value)
            if sig is None or sig.is_float:
                row.append(None)
            else:
                row.append(max(_decimals(float(sig.scale)), _decimals(float(sig.offset))))
        out.append(row)
    return out


def _decimals(x: float) -> int:
    """The fewest decimals that write ``x`` (to 1e-12), at most 15."""
    for d in range(16):
        if abs(round(x, d) - x) <= 1e-12 * max(1.0, abs(x)):
            return d
    return 15


class LaneChannels:
    """Which channels each input id arrived on: a sensor id on two channels of a log
    replayed without ``--channel`` is voted from whichever came last, so it is warned."""

    def __init__(self) -> None:
        self._first: dict[int, Any] = {}
        self.both: dict[int, set[Any]] = {}

    def see(self, key: int, channel: Any) -> None:
        first = self._first.setdefault(key, channel)
        if first != channel:
            self.both.setdefault(key, {first}).add(channel)

    def warnings(self) -> list[str]:
        if not self.both:
            return []
        ids = ", ".join(
            f"{_key_name(k)} on {' and '.join(sorted(map(str, c)))}"
            for k, c in sorted(self.both.items())
        )
        return [
            f"input ids on more than one channel, voted from whichever came last: {ids}; "
            "replay one channel with --channel"
        ]


def silent_variables(pipeline: Any) -> list[str]:
    """The variables none of whose sensors sent a usable frame."""
    return [
        var.name
        for v, var in enumerate(pipeline.config.variables)
        if not np.isfinite(pipeline.t_last[v]).any()
    ]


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
