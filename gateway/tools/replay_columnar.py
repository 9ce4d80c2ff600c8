"""The columnar replay: a log read in chunks of arrays, fed to the pipeline per step.

:func:`gateway.tools.replay.replay` takes this path when it can (:func:`why_not_columnar`
says why not otherwise, and the summary shows it): one log (several are merged frame by
frame), one bus (redundant buses admit and deduplicate each frame on its own) and a
config :mod:`gateway.core.columnar` takes (timer mode, no E2E-protected inputs, no Reset
inhibit conditions). Every replay option is the per-frame path's: gaps crossed
(``max_gap``, the state carried or not), Resets on cue (the stepping core's own
schedule), the gateway's own frames left out before their time is looked at, or kept.

The steps are the stepping core's own (:class:`gateway.core.stepper.Stepper`), at the
same slot deadlines: for each deadline the frames before it are fed at once
(:class:`ColumnarFeed`), written to the output log in bulk (the bytes python-can's
writers make: BLF objects built with numpy, candump lines one format per frame, ASC
lines built with numpy around the text python-can's writer gives each line shape,
:mod:`gateway.files.logs.asc_out`), then the slot is closed; a pause longer than ``max_gap`` is
crossed between two frames as :meth:`Stepper.run` crosses it. The outputs are byte for
byte those of the per-frame path (tests/test_replay_columnar.py).
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np
from can.util import channel2int

from gateway.core.columnar import ColumnarFeed, unsupported
from gateway.core.stepper import Gap
from gateway.files.logs import asc_out
from gateway.files.logs.bulk import ERROR, EXT, FD, REMOTE, RX, BulkSource, Frames
from gateway.voter.roles import NOT_OUTPUTS, VOTER_ROLES


def why_not_columnar(gateway: Any, logs: Any, pipeline: Any = None) -> str | None:
    """Why this replay takes the per-frame path (None: the columnar one can take it);
    ``pipeline``: the one fed (default the gateway's)."""
    pipeline = gateway.pipeline if pipeline is None else pipeline
    if len(logs.sources) != 1:
        return "several logs are merged frame by frame"
    if pipeline.redundancy is not None or logs.sources[0].buses is not None:
        return "redundant buses: each frame is admitted or deduplicated on its own"
    return unsupported(pipeline, gateway.settings.mode)


def bulk_source(logs: Any) -> BulkSource:
    """The one log of ``logs`` as a :class:`BulkSource` (put in its place, so that the
    set's reports are the bulk source's)."""
    old = logs.sources[0]
    src = BulkSource(old.path, channel=old.channel)
    src.start, src.stop = old.start, old.stop
    logs.sources[0] = src
    return src


def run_columnar(
    gateway: Any,
    logs: Any,
    start: Callable[[float], Any],
    on_step: Callable[[Any], None],
    on_gap: Callable[[Gap], None],
    writer: Any,
    *,
    counts: tuple[Counter[int], Counter[int], Any, list[Any]],
    known: set[int],
    own: set[int],
    keep_own: bool,
    max_gap: float,
    carry: bool,
    progress: Callable[[int], None],
    later: StepOutputs | None = None,
) -> tuple[int, Callable[[Any], None], Callable[[], None]]:
    """Replay the one log of ``logs`` as the per-frame loop of
    :func:`gateway.tools.replay.replay` does; returns the frames read, what takes the
    steps after them and what ends the replay's outputs. ``start(t0)`` makes the stepper;
    ``counts``: the replay's frames per id, own frames seen, channels per input id
    (``LaneChannels``) and the output channel, updated per chunk. ``later``: the
    replay's outputs, encoded and written a run of steps at once (:class:`_ChunkOutputs`)
    where :func:`why_not_later` allows it; else ``on_step`` writes each step's."""
    per_id, own_seen, lanes_of, out_channel = counts
    src = bulk_source(logs)
    out = _BulkWriter(writer)
    known_keys = np.array(sorted(known), np.int64)
    own_keys = np.array(sorted(own), np.int64)
    chunked: _ChunkOutputs | None = None
    if later is not None and why_not_later(gateway.pipeline, writer) is None:
        chunked = _ChunkOutputs(gateway.pipeline, out, later, out_channel)
        gateway.pipeline.encode_later = True

    def on_chunk(chunk: Frames) -> np.ndarray | None:
        key = chunk.key.astype(np.int64)
        keys, n = np.unique(key, return_counts=True)
        per_id.update(dict(zip(keys.tolist(), n.tolist(), strict=True)))
        mine = None
        if own_keys.size:
            mine = np.isin(key, own_keys) & ((chunk.flags & (REMOTE | ERROR)) == 0)
            if mine.any():
                keys, n = np.unique(key[mine], return_counts=True)
                own_seen.update(dict(zip(keys.tolist(), n.tolist(), strict=True)))
            else:
                mine = None
        if known_keys.size:
            hit = np.flatnonzero(np.isin(key, known_keys))
            if hit.size:
                # each (id, channel) in the order first seen: what LaneChannels keeps
                pairs = key[hit] * (len(chunk.channels) + 1) + chunk.channel[hit]
                _, first = np.unique(pairs, return_index=True)
                for i in hit[np.sort(first)].tolist():
                    lanes_of.see(int(key[i]), chunk.channels[int(chunk.channel[i])])
        return None if keep_own else mine

    tick = getattr(logs, "tick", None)  # a fleet's count of frames read (replay_fleet)
    read = [0]

    def told(size: int) -> None:
        progress(src.bytes_read())
        read[0] += size
        if tick is not None:
            tick(read[0])

    def handed(write: Callable[[Frames, int, int], None]) -> Callable[[Frames, int, int], None]:
        """``write`` of the frames handed over, which also sets the output frames' channel:
        the first input frame's with a known id, from the step after it on (as frame by
        frame, where it is set as that frame is read)."""
        seen: list[Any] = [None, -1]  # a chunk and the index of its first known frame

        def on_frames(chunk: Frames, lo: int, hi: int) -> None:
            if out_channel[0] is None and known_keys.size:
                if seen[0] is not chunk:
                    hit = np.flatnonzero(np.isin(chunk.key.astype(np.int64), known_keys))
                    seen[:] = [chunk, int(hit[0]) if hit.size else -1]
                i = seen[1]
                if 0 <= i < hi:
                    out_channel[0] = chunk.channels[int(chunk.channel[i])]
            write(chunk, lo, hi)

        return on_frames

    feed = ColumnarFeed(gateway.pipeline)
    begin, step, frames, finish = start, on_step, out.write, lambda: None
    after_chunk: Callable[[], None] | None = None
    if chunked is not None:

        def starts(t0: float) -> Any:
            chunked.stepper = start(t0)
            return chunked.stepper

        begin, step, frames = starts, chunked.step, chunked.frames
        finish, after_chunk = chunked.finish, chunked.after_chunk
    n = drive(feed, src, begin, step, on_chunk, handed(frames), told, max_gap=max_gap,
              carry=carry, on_gap=on_gap, after_chunk=after_chunk)  # fmt: skip
    gateway.columnar_paths = feed.paths
    return n, step, finish


class StepOutputs(NamedTuple):
    """What a replay writes per step besides the output log: the per-cycle CSVs (one per
    variable, header written) with their formatters, and what it does for every step
    besides (events, record), called at the step."""

    csvs: Sequence[Any]
    rows: Any  # gateway.files.csvio.RowFormatter
    inputs: Any  # gateway.files.csvio.InputFormatter
    origin: float  # the CSVs' time 0
    each_step: Callable[[Any], None]


def why_not_later(pipeline: Any, writer: Any) -> str | None:
    """Why the outputs of this replay are encoded and written step by step (None: a chunk
    of steps at once): an output log other than BLF (the fast writer), ASC (its lines
    from arrays) or candump, an output or status frame that is CAN FD or longer than 8
    bytes, or outputs that must be encoded frame by frame
    (:meth:`Pipeline.can_encode_later`)."""
    from gateway.files.logs import write as _write

    fast = {"blf": _write._FAST_BLF, "log": True, "asc": asc_out.takes(writer._writer)}
    if not fast.get(writer.fmt, False):
        return f"the output log format {writer.fmt}"
    messages = [*pipeline.output_messages, *(e.message for e in pipeline.status_encoders)]
    for m in messages:
        if m.is_fd or m.length > 8:
            return f"{m.name} is a CAN FD frame"
    return pipeline.can_encode_later()


def drive(
    feed: ColumnarFeed,
    src: BulkSource,
    start: Callable[[float], Any],
    on_step: Callable[[Any], None],
    on_chunk: Callable[[Frames], np.ndarray | None] | None = None,
    on_frames: Callable[[Frames, int, int], None] | None = None,
    progress: Callable[[int], None] | None = None,
    *,
    max_gap: float = math.inf,
    carry: bool = False,
    on_gap: Callable[[Gap], None] | None = None,
    after_chunk: Callable[[], None] | None = None,
) -> int:
    """The columnar loop (the replay's and the sweep capture's), the stepping core's
    ``run`` on chunks: each chunk of ``src`` fed up to each slot deadline of the stepper
    ``start(t0)`` makes, its frames handed to ``on_frames(chunk, lo, hi)`` before the slot
    is closed (``on_step`` for its step). ``on_chunk`` sees every chunk as read and may
    return a mask of frames to leave out, as if they were not in the log (no time, no
    output). A pause between two frames longer than ``max_gap`` is crossed
    (:meth:`Stepper.cross`) and handed to ``on_gap``. ``after_chunk()`` once a chunk's
    frames and steps are all handed over. Returns the frames read."""
    stepper: Any = None
    n = 0
    last = math.nan  # the newest frame's time (not left out)
    for chunk in src.chunks():
        n += len(chunk)
        drop = on_chunk(chunk) if on_chunk is not None else None
        if drop is not None:
            chunk = chunk.take(~drop)
        size = len(chunk)
        if size:
            t = chunk.t
            if stepper is None:
                stepper = start(float(t[0]))
                last = float(t[0])
            feed.load(t, chunk.key, chunk.flags, chunk.can_id, chunk.length, chunk.data)
            pause = np.empty(size)  # from the frame before (the last chunk's for the first)
            pause[0] = t[0] - last
            pause[1:] = np.diff(t)
            gaps = np.flatnonzero(pause > max_gap).tolist()
            lo = 0
            for end in [*gaps, size]:
                if end > lo:  # the frames up to the gap (or the chunk's end), slot by slot
                    newest = float(t[end - 1])
                    while stepper.deadline <= newest:
                        deadline = stepper.deadline
                        hi = int(np.searchsorted(t, deadline, side="left"))
                        feed.apply(hi)
                        if on_frames is not None:
                            on_frames(chunk, lo, hi)
                        lo = hi
                        for step in stepper.advance_to(deadline):
                            on_step(step)
                    feed.apply(end)
                    if on_frames is not None:
                        on_frames(chunk, lo, end)
                    lo = end
                    last = newest
                if end < size:  # a gap before the frame at ``end``
                    steps, gap = stepper.cross(last, float(t[end]), carry=carry)
                    for step in steps:
                        on_step(step)
                    if on_gap is not None:
                        on_gap(gap)
        if after_chunk is not None:
            after_chunk()
        if progress is not None:
            progress(size)
    return n


class _BulkWriter:
    """Input frames into the replay's :class:`LogWriter`, as its per-frame writes would."""

    def __init__(self, writer: Any) -> None:
        from gateway.files.logs import write as _write

        self.w = writer
        self.fmt = writer.fmt
        self.fast_blf = self.fmt == "blf" and _write._FAST_BLF
        self.fast_asc = self.fmt == "asc" and asc_out.takes(writer._writer)
        self._cached: Frames | None = None
        self._records = memoryview(b"")
        self._lines: list[tuple[Frames, str, np.ndarray] | None] = [None, None]

    def write(self, chunk: Frames, lo: int, hi: int) -> None:
        if hi <= lo:
            return
        if self.fmt == "blf" and self.fast_blf:
            self._blf(chunk, lo, hi)
        elif self.fmt == "log":
            self._candump(chunk, lo, hi)
        elif self.fast_asc:
            self._asc(chunk, lo, hi)
        else:
            self._per_frame(chunk, lo, hi)

    def _per_frame(self, chunk: Frames, lo: int, hi: int) -> None:
        write = self.w.write
        t = chunk.t
        for i in range(lo, hi):
            write(chunk.message(i), float(t[i]))

    def _blf(self, chunk: Frames, lo: int, hi: int) -> None:
        """python-can's CAN_MESSAGE objects (the bytes of the writer's one-struct path)."""
        fl = chunk.flags[lo:hi]
        dlc = chunk.dlc[lo:hi]
        simple = ((fl & (ERROR | FD)) == 0) & (dlc <= 8)
        if not simple.all():  # FD and error frames: python-can's own path, in order
            bounds = [0, *(np.flatnonzero(simple[1:] != simple[:-1]) + 1).tolist(), hi - lo]
            for a, b in itertools.pairwise(bounds):
                if simple[a]:
                    self._blf_run(chunk, lo + a, lo + b)
                else:
                    self._per_frame(chunk, lo + a, lo + b)
            return
        self._blf_run(chunk, lo, hi)

    def _blf_run(self, chunk: Frames, lo: int, hi: int) -> None:
        bw = self.w._writer
        if bw.start_timestamp is None:
            bw.start_timestamp = int(float(chunk.t[lo]) * 1000) / 1000
        if self._cached is not chunk:  # the objects of the whole chunk, built once
            self._cached = chunk
            self._records = memoryview(self._objects(chunk, bw))
        bw._buffer.append(self._records[48 * lo : 48 * hi])
        bw._buffer_size += 48 * (hi - lo)
        bw.object_count += hi - lo
        bw.stop_timestamp = float(chunk.t[hi - 1])
        while bw._buffer_size >= bw.max_container_size:
            bw._flush()
        self.w.frames += hi - lo

    def _objects(self, chunk: Frames, bw: Any) -> bytes:
        """Every frame of ``chunk`` as the writer's 48-byte CAN_MESSAGE object (only those of
        classic data and remote frames are used)."""
        lo, hi = 0, len(chunk)
        fl = chunk.flags[lo:hi]
        dlc = np.minimum(chunk.dlc[lo:hi], 255)
        chan = np.array([self._blf_channel(bw, c) for c in chunk.channels] or [0], np.uint16)
        rec = _blf_records(chunk.t[lo:hi], bw.start_timestamp)
        rec["chan"] = chan[chunk.channel[lo:hi]]
        rec["flags"] = np.where(fl & REMOTE, 0x80, 0) | np.where(fl & RX, 0, 1)
        rec["dlc"] = dlc
        rec["id"] = chunk.can_id[lo:hi] | np.where(fl & EXT, np.uint32(0x80000000), np.uint32(0))
        rec["data"] = chunk.data[lo:hi, :8]
        return rec.tobytes()

    def _blf_channel(self, bw: Any, channel: Any) -> int:
        number = channel2int(channel)
        return int(bw.channel if number is None else number + 1)

    def _asc(self, frames: Frames, lo: int, hi: int) -> None:
        """python-can's ASC lines (``ASCWriter.on_message_received``), formatted for all of
        ``frames`` at once (:func:`asc_out.asc_lines`) and written a range at a time. The
        first frame of the log goes through the writer: it writes the header and sets the
        start the times are relative to."""
        aw = self.w._writer
        if hi <= lo:
            return
        if not aw.header_written:
            self._per_frame(frames, lo, lo + 1)
            lo += 1
            if lo == hi:
                return
        lines = self._asc_text(frames, aw)
        if lines is None:
            self._per_frame(frames, lo, hi)
            return
        text, at = lines
        aw.file.write(text[at[lo] : at[hi]])
        self.w.frames += hi - lo

    def _asc_text(self, frames: Frames, aw: Any) -> tuple[str, np.ndarray] | None:
        """The lines of ``frames`` and their offsets, kept for the two frame sets written
        last (a chunk's input frames and a run of steps' frames alternate)."""
        for entry in self._lines:
            if entry is not None and entry[0] is frames:
                self._lines = [entry, *(e for e in self._lines if e is not entry)]
                return entry[1], entry[2]
        lines = asc_out.asc_lines(frames, aw.started, aw.channel)
        if lines is None:
            return None
        self._lines = [(frames, *lines), self._lines[0]]
        return lines

    def _candump(self, chunk: Frames, lo: int, hi: int) -> None:
        """python-can's candump lines (``CanutilsLogWriter.on_message_received``)."""
        cw = self.w._writer
        t = chunk.t
        if cw.last_timestamp is None:
            cw.last_timestamp = float(t[lo]) or 0.0
        first = cw.last_timestamp
        names = []
        for c in chunk.channels:
            ch = c if c is not None else cw.channel
            if isinstance(ch, int) or (isinstance(ch, str) and ch.isdigit()):
                ch = f"can{ch}"
            names.append(ch)
        lines = []
        fl_all, ids, ch_all = chunk.flags, chunk.can_id, chunk.channel
        lengths, data = chunk.length, chunk.data
        for i in range(lo, hi):
            ts = float(t[i])
            if ts < first:
                ts = first
            f = int(fl_all[i])
            head = f"({ts:f}) {names[ch_all[i]]}"
            if f & ERROR:
                # the error class as the id, python-can's bus error for none (_CandumpWriter)
                ident, eol = f"{0x20000000 | (int(ids[i]) or 0x80):08X}#", "\n"
            else:
                ident = f"{int(ids[i]):08X}#" if f & EXT else f"{int(ids[i]):03X}#"
                eol = " R\n" if f & RX else " T\n"
            if f & REMOTE:
                lines.append(f"{head} {ident}R{eol}")
                continue
            body = data[i, : lengths[i]].tobytes().hex().upper()
            if f & FD:
                fdf = (1 if f & 16 else 0) | (2 if f & 32 else 0)
                lines.append(f"{head} {ident}#{fdf:X}{body}{eol}")
            else:
                lines.append(f"{head} {ident}{body}{eol}")
        cw.file.write("".join(lines))
        self.w.frames += hi - lo


#: the steps and the input frames a :class:`_ChunkOutputs` holds at most before it writes
#: them (a log with a long gap closes many thousands of slots in one chunk; a chunk of a
#: BLF file is one container, often of a few thousand frames: writing fewer, longer runs
#: of steps at once is what saves numpy's per-call cost)
MAX_STEPS = 1024
MAX_FRAMES = 1 << 17
#: the fields of a step's output the CSVs and the output frames take
_FIELDS = tuple(r.name for r in VOTER_ROLES if r.name not in NOT_OUTPUTS)
_HEX = np.frombuffer(b"0123456789ABCDEF", np.uint8)


class _ChunkOutputs:
    """The outputs of a chunk of steps, encoded and written at once, in the per-frame
    path's order and bytes: at each step (:meth:`step`) its outputs are copied and its
    status values taken (the counters of that moment); at :meth:`flush` (every
    :data:`MAX_STEPS` steps or :data:`MAX_FRAMES` input frames, and at the end) the CSV
    rows are formatted per variable (with the bank inputs of each step), the output and
    status payloads packed per message for all the steps
    (:meth:`Pipeline.encode_many`, :meth:`StatusEncoder.encode_many`), and the output log
    gets the input frames and the steps' frames interleaved as they came: each step's
    frames after the input frames before its deadline. What a step does besides (events,
    record) is done at the step (``later.each_step``)."""

    def __init__(self, pipeline: Any, out: _BulkWriter, later: StepOutputs,
                 out_channel: list[Any]) -> None:  # fmt: skip
        self.p = pipeline
        self.out = out
        self.later = later
        self.out_channel = out_channel
        self.stepper: Any = None
        self.status = pipeline.status_encoders
        self.msgs = pipeline.output_messages
        self.n = 0
        self.bufs: dict[str, np.ndarray] = {}
        self.reset = np.zeros((MAX_STEPS, len(self.msgs)), bool)
        self.values = np.zeros((MAX_STEPS, len(self.msgs), 4))  # the steps' bank inputs
        self.valid = np.zeros((MAX_STEPS, len(self.msgs), 4), bool)
        self.t = np.zeros(MAX_STEPS)
        self.rel: list[float] = []
        self.channels: list[Any] = []
        self.due: list[tuple[int, dict[str, int]]] = []  # (step, status values)
        self.pending: list[tuple[Frames, int, int] | int] = []  # input ranges and steps
        self.held = 0  # input frames in pending

    def frames(self, chunk: Frames, lo: int, hi: int) -> None:
        if hi > lo:
            self.pending.append((chunk, lo, hi))
            self.held += hi - lo

    def after_chunk(self) -> None:
        if self.held >= MAX_FRAMES:
            self.flush()

    def step(self, step: Any) -> None:
        k = self.n
        o = step.result.output
        bufs = self.bufs
        if not bufs:
            for name in _FIELDS:
                a = np.asarray(getattr(o, name))
                bufs[name] = np.zeros((MAX_STEPS, *a.shape), a.dtype)
        for name in _FIELDS:
            bufs[name][k] = getattr(o, name)
        self.reset[k] = step.result.reset
        seen = self.p.last_inputs  # what the step voted (the CSV rows' input cells)
        self.values[k] = seen.values
        self.valid[k] = seen.valid
        self.t[k] = step.t
        self.rel.append(round(step.t - self.later.origin, 9))  # as the per-frame rows
        self.channels.append(self.out_channel[0])
        if step.status_due:
            values = self.p.status_sent(self.stepper.counters())
            if values is not None:
                self.due.append((k, values))
        self.pending.append(k)
        self.n = k + 1
        self.later.each_step(step)
        if self.n == MAX_STEPS:
            self.flush()

    def finish(self) -> None:
        self.flush()
        self.p.encode_later = False

    def flush(self) -> None:
        n = self.n
        if n:
            o = SimpleNamespace(**{k: a[:n] for k, a in self.bufs.items()})
            tails = self.later.inputs.cells_many(self.values[:n], self.valid[:n], self.reset[:n])
            texts = self.later.rows.rows_many(self.rel, o, tails)
            for f, text in zip(self.later.csvs, texts, strict=True):
                f.write(text)
            payloads = self.p.encode_many(o, self.reset[:n])
            status = [enc.encode_many([v for _, v in self.due]) for enc in self.status]
            if self.out.fmt == "blf":
                self._blf(n, payloads, status)
            elif self.out.fmt == "asc":
                self._asc(n, payloads, status)
            else:
                self._candump(n, payloads, status)
        else:
            for entry in self.pending:
                assert not isinstance(entry, int)
                self.out.write(*entry)
        self.n = self.held = 0
        self.rel, self.channels, self.due, self.pending = [], [], [], []

    def _counts(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per step: the frames it writes, where they start among the steps' frames; the
        steps the status frames are due after."""
        due = np.array([k for k, _ in self.due], np.int64)
        counts = np.full(n, len(self.msgs), np.int64)
        counts[due] += len(self.status)
        starts = np.zeros(n + 1, np.int64)
        np.cumsum(counts, out=starts[1:])
        return counts, starts, due

    def _frames(self, n: int, payloads: list[np.ndarray], status: list[np.ndarray]) -> Frames:
        """The steps' frames in the order they are written (each step's outputs, then its
        status frames when due), sent (not Rx), at the step's time on its channel."""
        counts, starts, due = self._counts(n)
        total = int(starts[-1])
        step_of = np.repeat(np.arange(n), counts)
        names = list(dict.fromkeys(self.channels))
        index = {c: i for i, c in enumerate(names)}
        channel = np.array([index[c] for c in self.channels], np.int32)[step_of]
        can_id = np.zeros(total, np.uint32)
        flags = np.zeros(total, np.uint8)
        size = np.zeros(total, np.int16)
        data = np.zeros((total, 8), np.uint8)
        groups = [(starts[:n] + v, m, p) for v, (m, p) in enumerate(zip(self.msgs, payloads))]
        groups += [(starts[due] + len(self.msgs) + s, enc.message, p)
                   for s, (enc, p) in enumerate(zip(self.status, status))]  # fmt: skip
        for at, m, p in groups:
            can_id[at] = m.frame_id
            flags[at] = EXT if m.is_extended_frame else 0
            size[at] = m.length
            data[at, : m.length] = p
        return Frames(self.t[:n][step_of], can_id, flags, size, size.copy(), data, channel, names)

    def _steps(self, n: int, write: Callable[[int, int, int], None]) -> None:
        """The pending input frames and the steps' frames in the order they came: for step
        ``k``, ``write(k, a, b)`` writes rows ``a:b`` of :meth:`_frames`."""
        starts = self._counts(n)[1]
        for entry in self.pending:
            if not isinstance(entry, int):
                self.out.write(*entry)
            else:
                write(entry, int(starts[entry]), int(starts[entry + 1]))

    def _blf(self, n: int, payloads: list[np.ndarray], status: list[np.ndarray]) -> None:
        """The steps' frames as the writer's 48-byte CAN_MESSAGE objects (those
        :meth:`_BulkWriter._objects` builds of input frames), written in order."""
        out = self.out
        bw = out.w._writer
        if bw.start_timestamp is None:  # the first frame of the log sets it (as python-can)
            first = next(e for e in self.pending if not isinstance(e, int))
            assert not isinstance(first, int)
            bw.start_timestamp = int(float(first[0].t[first[1]]) * 1000) / 1000
        fr = self._frames(n, payloads, status)
        records = memoryview(out._objects(fr, bw))

        def write(k: int, a: int, b: int) -> None:
            bw._buffer.append(records[48 * a : 48 * b])
            bw._buffer_size += 48 * (b - a)
            bw.object_count += b - a
            bw.stop_timestamp = float(self.t[k])
            while bw._buffer_size >= bw.max_container_size:
                bw._flush()
            out.w.frames += b - a

        self._steps(n, write)

    def _asc(self, n: int, payloads: list[np.ndarray], status: list[np.ndarray]) -> None:
        """The steps' frames as python-can's ASC lines (:meth:`_BulkWriter._asc`), in order."""
        fr = self._frames(n, payloads, status)
        self._steps(n, lambda k, a, b: self.out._asc(fr, a, b))

    def _candump(self, n: int, payloads: list[np.ndarray], status: list[np.ndarray]) -> None:
        """The steps' frames as python-can's candump lines, written in order."""
        out = self.out
        cw = out.w._writer
        rows = _lines(self.msgs, payloads)
        status_rows = _lines([e.message for e in self.status], status) if self.status else []
        extra = dict(zip((k for k, _ in self.due), status_rows, strict=False))
        first = cw.last_timestamp
        t = self.t
        write = cw.file.write
        for entry in self.pending:
            if not isinstance(entry, int):
                out.write(*entry)
                continue
            ts = float(t[entry])
            if first is not None and ts < first:
                ts = first
            ch = self.channels[entry]
            ch = ch if ch is not None else cw.channel
            if isinstance(ch, int) or (isinstance(ch, str) and ch.isdigit()):
                ch = f"can{ch}"
            text = rows[entry] + extra.get(entry, "")
            write(text.replace("\0", f"({ts:f}) {ch} "))
        out.w.frames += int(self._counts(n)[1][-1])


def _lines(messages: Sequence[Any], payloads: Sequence[np.ndarray]) -> list[str]:
    """Per row of the payloads, the candump lines of the messages' frames (sent, classic),
    each behind a NUL that stands for its time and channel."""
    n = len(payloads[0])
    parts = []
    for m, p in zip(messages, payloads, strict=True):
        ident = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
        head = np.frombuffer(f"\0{ident}#".encode(), np.uint8)
        h, w = head.size, 2 * p.shape[1]
        block = np.empty((n, h + w + 3), np.uint8)
        block[:, :h] = head
        block[:, h : h + w : 2] = _HEX[p >> 4]
        block[:, h + 1 : h + w : 2] = _HEX[p & 15]
        block[:, h + w :] = np.frombuffer(b" T\n", np.uint8)
        parts.append(block)
    rows = np.concatenate(parts, axis=1)
    width = rows.shape[1]
    text = rows.tobytes().decode("ascii")
    return [text[k * width : (k + 1) * width] for k in range(n)]


_BLF48 = np.dtype([
    ("sig", "S4"), ("hsize", "<u2"), ("hver", "<u2"), ("size", "<u4"), ("type", "<u4"),
    ("tflags", "<u4"), ("client", "<u2"), ("ver", "<u2"), ("ns", "<u8"), ("chan", "<u2"),
    ("flags", "u1"), ("dlc", "u1"), ("id", "<u4"), ("data", "u1", (8,)),
])  # fmt: skip


def _blf_records(t: np.ndarray, start: float) -> np.ndarray:
    """CAN_MESSAGE objects at the times ``t``, their headers filled as python-can's writer
    fills them (nanoseconds since ``start``, truncated, never negative)."""
    rec = np.zeros(t.shape[0], _BLF48)
    rec["sig"] = b"LOBJ"
    rec["hsize"] = 32
    rec["hver"] = 1
    rec["size"] = 48
    rec["type"] = 1
    rec["tflags"] = 2
    ns = ((t - start) * 1e9).astype(np.int64)
    rec["ns"] = np.where(ns > 0, ns, 0)
    return rec
