"""The demo's summary (stdout): the run told as the paper's section 4 tells it.

Every line is derived from the run: the scenario's faults from the simulator's
fault list, the voter's responses from the timeline (episodes of instantaneous
miscompare, the fault events, the quality and voted value after each, the
cause of each persistent miscompare from the voter's state), and beside each
the time the paper gives for it (:data:`gateway.tools.demo.paper.SECTION4`). Then how
the run ends, what the paper expects next (a Reset) and how to send one on a
bench, and whether the machine kept real time.
"""

from __future__ import annotations

import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gateway.core.pipeline import FaultEvent
from gateway.tools.demo.calibrate import Calibration
from gateway.tools.demo.machine import Blame
from gateway.tools.demo.paper import SECTION4, TOLERANCE_S, Reported
from gateway.tools.demo.reasons import BY_NAME, label
from gateway.tools.demo.timeline import Cycle, RealTime, Timeline

PAPER = 'Oliveira & Galvão, "A four-signal voting algorithm for aircraft redundant sensors"'

#: instantaneous miscompares closer than this are one episode (an oscillation's peaks)
EPISODE_GAP_S = 1.0

#: the columns of the narrative: time, the paper's time, then the text
TIME_W, PAPER_W = 8, 7


@dataclass
class Item:
    """One line of the narrative."""

    t: float
    order: int  # inputs first, then the voter, at one time
    text: str
    keys: tuple[tuple[int, str], ...] = ()  # (signal, what) for matching the paper's times
    after: str = ""  # the vote after it: "quality 3, voted 3.00"
    paper: Reported | None = None
    notes: list[str] = field(default_factory=list)


# -- the scenario's faults --------------------------------------------------------------


def _fault_words(f: dict[str, Any], params: Any, duration_s: float) -> str:
    a, kind = f["args"], f["kind"]
    until = f" until {f['end_s']:.2f} s" if f["end_s"] < duration_s else ""
    if kind == "spike":
        return f"spikes by {a['value']:+.2f}{until}"
    if kind == "drift":
        to = f" to {a['to']:.2f}" if "to" in a else f" at {a['rate']:+g}/s"
        return f"drifts{to}{until}, then recovers"
    if kind == "freeze":
        return f"freezes at {a['value']:.2f}{until}"
    if kind == "stuck":
        return f"sticks at its last value{until}"
    if kind == "saturation":
        edge = ""
        if a["limit"] == params.range.upper:
            edge = " (the upper limit of the range check)"
        elif a["limit"] == params.range.lower:
            edge = " (the lower limit of the range check)"
        return f"saturates at {a['limit']:.2f}{edge}{until}"
    if kind == "oscillation":
        w = f"{a['rad_s']:g} rad/s" if "rad_s" in a else f"{a['frequency_hz']:g} Hz"
        o = params.oscillation
        return (
            f"oscillates, amplitude {a['amplitude']:g} at {w} (the oscillation detector's "
            f"band: {o.band_low_rad_s:g} to {o.band_high_rad_s:g} rad/s){until}"
        )
    rest = ", ".join(f"{k} {v}" for k, v in a.items())
    return f"{kind} ({rest}){until}" if rest else f"{kind}{until}"


def input_items(faults: Iterable[dict[str, Any]], timeline: Timeline) -> list[Item]:
    duration = timeline.slots * timeline.period
    items = []
    for f in faults:
        v = timeline.names.index(f["variable"])
        params = timeline.config.variables[v].params
        who = "both pairs" if f["signal"] is None else f"S{f['signal']}"
        cycle = timeline.cycle(int(f["first_cycle"]))
        items.append(
            Item(
                f["start_s"],
                0,
                f"input: {who} {_fault_words(f, params, duration)}",
                after="" if cycle is None else _after(cycle, v),
            )
        )
    return items


# -- the voter's responses ----------------------------------------------------------------


def _after(cycle: Cycle, v: int) -> str:
    o = cycle.out
    q = int(o.quality[v])
    if q == 0:
        return f"quality 0, voted value frozen at {float(o.voted[v]):.2f}"
    return f"quality {q}, voted {float(o.voted[v]):.2f}"


def inst_items(timeline: Timeline, v: int) -> list[Item]:
    """Episodes of instantaneous miscompare per lane (peaks closer than a second: one)."""
    inst_role = BY_NAME["inst"]
    slots = np.flatnonzero(timeline.stepped)
    if not slots.size:
        return []
    on = timeline.output("inst")[:, v].astype(bool)  # (steps, 4)
    valid = timeline.output("valid")[:, v].astype(bool)
    t = slots * timeline.period
    items = []
    for i in range(4):
        k = np.flatnonzero(np.diff(np.concatenate(([False], on[:, i], [False])).astype(np.int8)))
        starts, ends = k[0::2], k[1::2]  # [start, end) cycle indices of each run
        episodes: list[list[tuple[int, int]]] = []
        for a, b in zip(starts.tolist(), ends.tolist()):
            if episodes and t[a] - t[episodes[-1][-1][1] - 1] < EPISODE_GAP_S:
                episodes[-1].append((a, b))
            else:
                episodes.append([(a, b)])
        for ep in episodes:
            a, b = ep[0][0], ep[-1][1]
            end = t[b] if b < len(t) else t[-1] + timeline.period
            times = "" if len(ep) == 1 else f", {len(ep)} times"
            text = (
                f"S{i + 1} {label(inst_role)} (§{inst_role.section}): out of the vote "
                f"until {end:.2f} s{times}, no fault declared"
            )
            if b < len(t) and not bool(valid[b, i]):
                text = text.replace(", no fault declared", ", then its fault is declared")
            first = timeline.cycle(int(slots[a]))
            assert first is not None
            items.append(Item(float(t[a]), 1, text, ((i + 1, "inst"),), _after(first, v)))
    return items


def _cause_words(cycle: Cycle, v: int, signal: int) -> str:
    for w, cause in cycle.causes:
        if w != v or cause.signal != signal:
            continue
        if cause.partner is not None and not cause.own:
            p = cause.partner
            return (
                f" by the two-valid rule (§2.3.2): S{p} and S{signal} were the only valid "
                f"signals and S{p}'s filter passed ON; the voter cannot tell which of the two "
                f"is right, so S{signal} fails too (its own filter was {cause.filt:.3f}, "
                f"below ON {cause.on:g})"
            )
        return f": its filter passed ON ({cause.filt:.3f} > {cause.on:g})"
    return ""


def event_items(timeline: Timeline, v: int) -> list[Item]:
    """The fault events, one line per signal and cycle (validity lost with its fault)."""
    name = timeline.names[v]
    params = timeline.config.variables[v].params
    heal = params.consolidation.healing_s
    items = []
    restored: dict[int, list[float]] = {}
    with_events = [c for k in sorted(timeline.events) if (c := timeline.cycle(k)) is not None]
    for c in with_events:
        for e in c.events:
            if e.variable == name and e.kind == "valid" and e.state == "restored":
                restored.setdefault(e.signal or 0, []).append(c.t)
    cleared: dict[int | None, float] = {}  # signal -> when its newest fault cleared
    for c in with_events:
        by_signal: dict[int | None, list[FaultEvent]] = {}
        for e in c.events:
            if e.variable == name:
                by_signal.setdefault(e.signal, []).append(e)
        for signal, events in by_signal.items():
            kinds = {(e.kind, e.state) for e in events}
            faults = [e for e in events if e.kind != "valid"]
            keys = tuple((signal or 0, f"{e.kind} {e.state}") for e in events)
            parts = []
            for e in faults:
                role = BY_NAME.get(e.kind)
                words = label(role) if role is not None else e.kind
                sec = f" (§{role.section})" if role is not None and role.section else ""
                text = f"{words} {e.state}{sec}"
                if e.kind == "miscompare" and e.state == "declared" and signal is not None:
                    cause = _cause_words(c, v, signal)
                    text = f"{words} {e.state}" + (
                        cause if cause.startswith(" by") else sec + cause
                    )
                if e.kind == "miscompare" and e.state == "cleared":
                    text += f": its filter fell below OFF {params.miscompare.persistent_off:g}"
                if e.state == "cleared" and signal is not None:
                    later = [t for t in restored.get(signal, []) if t >= c.t]
                    back = f"at {later[0]:.2f} s" if later else f"due at {c.t + heal:.2f} s"
                    if not bool(c.out.valid[v, signal - 1]):
                        text += (
                            f"; its validity comes back after the {heal:g} s healing time ({back})"
                        )
                parts.append(text)
            if ("valid", "lost") in kinds:
                parts.append("validity lost: out of the vote")
            if ("valid", "restored") in kinds:
                since = cleared.get(signal)
                parts.append(
                    f"validity restored (§{BY_NAME['valid'].section}): the {heal:g} s healing time "
                    f"has passed since its fault cleared at {since:.2f} s; back in the vote"
                    if since is not None
                    else f"validity restored (§{BY_NAME['valid'].section}): back in the vote"
                )
            for e in faults:
                if e.state == "cleared":
                    cleared[signal] = c.t
            who = f"S{signal} " if signal is not None else ""
            items.append(Item(c.t, 2, who + "; ".join(parts), keys, _after(c, v)))
    return items


def _match_paper(items: Sequence[Item], reported: Sequence[Reported]) -> None:
    """Put the paper's time beside the item it belongs to (n-th of its kind on its signal)."""
    seen: dict[tuple[int, str], int] = {}
    index: dict[tuple[int, str, int], Item] = {}
    for item in items:
        for key in item.keys:
            seen[key] = seen.get(key, 0) + 1
            index.setdefault((*key, seen[key]), item)
    for r in reported:
        found = index.get((r.signal, r.what, r.nth))
        if found is not None and found.paper is None:
            found.paper = r
            if r.note:
                found.notes.append(r.note)


def narrative(timeline: Timeline, faults: Iterable[dict[str, Any]]) -> list[Item]:
    items = input_items(faults, timeline)
    for v in range(len(timeline.names)):
        items += inst_items(timeline, v) + event_items(timeline, v)
    items.sort(key=lambda it: (round(it.t, 6), it.order))
    _match_paper([it for it in items if it.order > 0], SECTION4)
    # the vote after an input fault only where no response of the voter says it already
    voter_times = {round(it.t, 6) for it in items if it.order > 0}
    for it in items:
        if it.order == 0 and round(it.t, 6) in voter_times:
            it.after = ""
    return items


def paper_check(items: Sequence[Item]) -> tuple[int, list[str]]:
    """(how many of the paper's times the run met, the ones it missed as words)."""
    given = [r for r in SECTION4 if r.t is not None]
    met, missed = 0, []
    by_report = {id(it.paper): it for it in items if it.paper is not None}
    for r in given:
        it = by_report.get(id(r))
        assert r.t is not None
        if it is not None and abs(it.t - r.t) <= TOLERANCE_S:
            met += 1
        else:
            when = "never" if it is None else f"at {it.t:.2f} s"
            missed.append(f"S{r.signal} {r.what} (paper: {r.paper} s; here {when})")
    return met, missed


# -- the text ---------------------------------------------------------------------------------


def _wrap(text: str, width: int, indent: str = "", first: str | None = None) -> list[str]:
    return textwrap.wrap(
        text,
        width=max(width, 40),
        initial_indent=indent if first is None else first,
        subsequent_indent=indent,
        break_on_hyphens=False,
    ) or [first or indent]


def narrative_lines(items: Sequence[Item], timeline: Timeline, width: int) -> list[str]:
    pad = " " * (TIME_W + PAPER_W + 3)
    lines = [f"{'time/s':>{TIME_W}} {'paper':>{PAPER_W}}  what happened"]
    stepped = np.flatnonzero(timeline.stepped)
    first = timeline.cycle(int(stepped[0])) if stepped.size else None
    if first is not None:
        for v, name in enumerate(timeline.names):
            inputs = " ".join(f"{x:.2f}" for x in first.values[v])
            text = f"start: {name} {_after(first, v)}, the median of {inputs}"
            lines += _wrap(text, width, pad, f"{first.t:{TIME_W}.2f} {'':>{PAPER_W}}  ")
    for it in items:
        paper = it.paper.paper if it.paper is not None else ""
        head = f"{it.t:{TIME_W}.2f} {paper:>{PAPER_W}}  "
        text = it.text + (f" -> {it.after}" if it.after else "")
        lines += _wrap(text, width, pad, head)
        for note in it.notes:
            lines += _wrap(f"(note: {note})", width, pad)
    return lines


def reset_hint(timeline: Timeline, v: int) -> list[str]:
    """How to send a Reset of variable ``v`` on a bench: its sources as cansend lines, and
    what the config's reset policy asks of them."""
    config, db = timeline.config, timeline.gw.db
    sends, idle = [], []
    refs = {(r.message, r.signal): r for r in config.variables[v].reset}
    for ref in refs.values():
        msg = db.get_message_by_name(ref.message)
        on = msg.encode({s.name: int(s.name == ref.signal) for s in msg.signals}, strict=False)
        off = msg.encode({s.name: 0 for s in msg.signals}, strict=False)
        fid = f"{msg.frame_id:08X}" if msg.is_extended_frame else f"{msg.frame_id:03X}"
        sends.append(
            f"    cansend vcan0 {fid}#{bytes(on).hex().upper()}   ({ref.message}.{ref.signal} = 1)"
        )
        idle.append(f"{fid}#{bytes(off).hex().upper()}")
    if not sends:
        return ["This config maps no Reset source: add a `reset` {message, signal} to send one."]
    policy = config.reset_policy
    rule = (
        f"A Reset acts on the rising edge of its signal (send {idle[0]} before the next one), "
        f"at most one per {policy.min_interval_s:g} s per variable"
    )
    if policy.allow_when:
        allowed = ", ".join(
            f"{c.name} is {' or '.join(str(x) for x in sorted(c.values))}"
            for c in policy.allow_when
        )
        rule += f", and only while {allowed}"
    return [*sends, rule + " (the config's reset_policy, docs/config.md)."]


def end_lines(timeline: Timeline, width: int) -> list[str]:
    last = timeline.latest
    if last is None:
        return []
    out = []
    for v, name in enumerate(timeline.names):
        q = int(last.out.quality[v])
        valid = "".join("1" if b else "0" for b in last.out.valid[v])
        if q > 0:
            out += _wrap(f"{name} ends at {_after(last, v)}, valid {valid}.", width)
            continue
        text = (
            f"{name} ends at quality 0: no signal is left to vote, so the voted value stays "
            f"frozen at {float(last.out.voted[v]):.2f} (§2.5), and stays so until a fault "
            "clears and heals, or a Reset comes. A Reset is what the paper expects next "
            "(§2.4: before each flight, or after the maintenance that repairs the faults): "
            "it removes every fault indication and restores the validities. On a vcan "
            "bench (config/bench.yaml, the same DBC), send the DBC's Reset frame:"
        )
        out += _wrap(text, width)
        hint = reset_hint(timeline, v)
        out += [line for line in hint if line.startswith("    cansend")]
        for line in hint:
            if not line.startswith("    cansend"):
                out += _wrap(line, width)
    return out


def real_time_lines(
    rt: RealTime | None,
    calibration: Calibration | None,
    width: int,
    period_s: float,
    blame: Blame | None = None,
) -> list[str]:
    if rt is None:
        text = (
            "Clock: virtual (--virtual). The stepping core took the simulator's frames at "
            "their own times, with no wall clock: this timeline is the same on any machine, "
            "however loaded."
        )
        return _wrap(text, width)
    played = rt.slots * period_s
    took = (
        f"The {played:g} s of the scenario took {rt.wall_s:.1f} s of wall time "
        f"({played / rt.speed:.1f} s at {rt.speed:g}x)."
    )
    if rt.kept:
        text = (
            f"Real time: kept at {rt.speed:g}x. Each of the {rt.slots} cycles voted its own "
            f"sensor frames in its own slot (0 deadlines skipped, 0 cycles on late or stale "
            f"frames), so this is, cycle for cycle, the timeline the stepping core gives on "
            f"a virtual clock. {took}"
        )
        if rt.late:
            text += (
                f" {rt.late} wake-ups came late (after a tenth of a period) but early enough "
                "to vote the right frames."
            )
        return _wrap(text, width)
    first = rt.first_off_slot
    parts = []
    if rt.skipped:
        parts.append(
            f"{len(rt.skipped)} slots got no vote at all: they were skipped after "
            f"{rt.overruns} overruns (an overrun is a cycle whose work ended after the next "
            "deadline; the gateway skips the deadlines it ran into rather than vote them in "
            "a burst)"
        )
    if rt.stale:
        parts.append(
            f"{len(rt.stale)} cycles voted late or stale frames (a sensor's frame arrived "
            f"after its cycle was voted, or more than its {rt.timeout_s:g} s timeout before; "
            f"{rt.timeouts} lane-cycles timed out and were voted invalid)" + _who_was_late(rt)
        )
    when = (
        ""
        if first is None
        else f" from the first of them on (cycle {first + 1}, t = {first * period_s:.2f} s)"
    )
    stall = ""
    if rt.max_late_s > 0:
        stall = (
            f" At its worst the loop woke up {rt.max_late_s * 1e3:.0f} ms late at a deadline, "
            f"where a cycle at {rt.speed:g}x lasts {period_s / rt.speed * 1e3:.2f} ms."
        )
    text = (
        f"Real time: NOT kept at {rt.speed:g}x. This machine could not keep real time for "
        f"{rt.off} of {rt.slots} cycles: " + "; ".join(parts) + ". So the live run's events "
        f"below are what it did, and{when} they are not the paper's timeline. {took}{stall}"
    )
    if calibration is None:
        text += " Try a lower --speed, or --virtual."
    elif calibration.holds(rt.speed):
        text += (
            f" {calibration.words()} So it was not the cost of a cycle: the machine stalled "
            "(it is busy), and a lower --speed may not help; --virtual shows the timeline on "
            "a virtual clock."
        )
    else:
        text += f" {calibration.words()} Try --speed {calibration.suggest():g}, or --virtual."
    lines = _wrap(text, width)
    if blame is not None:
        lines += _wrap(blame.line(), width)
    return lines


def _who_was_late(rt: RealTime) -> str:
    """Of the stale cycles: how many the sensors sent late, how many the loop took late."""
    if not rt.timed_sends or not rt.stale:
        return ""
    sent, took = len(rt.sent_late), len(rt.stale) - len(rt.sent_late)
    text = (
        f"; in {sent} of them a sensor frame was sent after its cycle's deadline (the "
        f"sensors' player woke up late: at worst {rt.max_send_late_s * 1e3:.1f} ms after a "
        f"frame's time, where a frame has {rt.half_period_s * 1e3:.2f} ms before its deadline)"
    )
    if took:
        text += (
            f", in {took} the frames were on the bus in time and the loop took them after "
            "the deadline"
        )
    return text


def _kinds(timeline: Timeline) -> set[str]:
    return {e.kind for events in timeline.events.values() for e in events}


def extra_kinds_lines(live: Timeline, reference: Timeline | None, width: int) -> list[str]:
    """The fault kinds the live run declared and the virtual clock's run does not."""
    if reference is None:
        return []
    extra = sorted(_kinds(live) - _kinds(reference))
    if not extra:
        return []
    words = ", ".join(label(BY_NAME[k]) if k in BY_NAME else k for k in extra)
    text = f"Not in the timeline on a virtual clock: {words}."
    if "flagged" in extra:
        text += (
            " The scenario keeps every validity bit at 1: these flagged faults are sensors "
            "whose frames came later than their timeout while the machine stalled (§2.3.1)."
        )
    return _wrap(text, width)


def counters_lines(counters: dict[str, Any], width: int) -> list[str]:
    if not counters:
        return []
    text = ", ".join(f"{v} {k}" for k, v in counters.items())
    return _wrap(f"Counters: {text}.", width)


def live_event_lines(timeline: Timeline, width: int, limit: int = 40) -> list[str]:
    """The fault events of a run, one line per cycle, signals of one kind together."""
    lines = []
    slots = sorted(timeline.events)
    for k in slots[:limit]:
        groups: dict[str, list[str]] = {}
        for e in timeline.events[k]:
            role = BY_NAME.get(e.kind)
            words = f"{label(role) if role is not None else e.kind} {e.state}"
            if len(timeline.names) > 1:
                words = f"{e.variable} {words}"
            groups.setdefault(words, []).append("-" if e.signal is None else f"S{e.signal}")
        text = "; ".join(f"{w}: {' '.join(sig)}" for w, sig in groups.items())
        lines += _wrap(text, width, " " * (TIME_W + 2), f"{k * timeline.period:{TIME_W}.2f}  ")
    if len(slots) > limit:
        lines.append(f"{'':{TIME_W}}  ... and {len(slots) - limit} more cycles with events")
    return lines or [f"{'':{TIME_W}}  (no fault events)"]


def summary(
    timeline: Timeline,
    faults: Iterable[dict[str, Any]],
    *,
    header: str,
    width: int = 100,
    realtime: RealTime | None = None,
    calibration: Calibration | None = None,
    counters: dict[str, Any] | None = None,
    reference: Timeline | None = None,
    blame: Blame | None = None,
) -> str:
    """The whole summary as text (one trailing newline).

    ``timeline``: the run; ``realtime``: how a live run kept real time (None: it ran on a
    virtual clock); ``reference``: the same frames on a virtual clock, told instead of a
    live run that did not keep real time.
    """
    faults = list(faults)
    out = [*_wrap(header, width), ""]
    out += [*real_time_lines(realtime, calibration, width, timeline.period, blame), ""]
    told: Timeline | None = timeline
    what = "What happened"
    if realtime is not None and not realtime.kept:
        out += _wrap(
            "What the live run did (its fault events; the live view showed them as they came):",
            width,
        )
        out += live_event_lines(timeline, width)
        out += [*extra_kinds_lines(timeline, reference, width), ""]
        told = reference
        what = (
            "What the gateway does when it keeps time (the same frames on a virtual clock, as "
            "--virtual plays them)"
        )
    if told is not None:
        items = narrative(told, faults)
        met, missed = paper_check(items)
        given = sum(1 for r in SECTION4 if r.t is not None)
        out += _wrap(
            f"{what}, each event at the start of the cycle that showed it, beside the time the "
            f"paper's section 4 gives for it ({PAPER}, §4):",
            width,
        )
        out += [*narrative_lines(items, told, width), ""]
        check = f"The paper's times: {met} of the {given} it gives met within {TOLERANCE_S:g} s"
        check += "." if not missed else f"; missed: {'; '.join(missed)}."
        out += [*_wrap(check, width), ""]
    out += end_lines(timeline, width)
    if counters:
        out += ["", *counters_lines(counters, width)]
    return "\n".join(out) + "\n"
