"""The monitor's screen: a :class:`~gateway.tools.monitor.model.View` as lines of rich Text.

Laid out for the terminal's size at each refresh, one line per row and none
wider than the terminal (rich measures and cuts, with an ellipsis), so nothing
wraps and an 80x24 terminal shows every part:

* the title (source, time, pause), the gateway's state and age of its heartbeat,
  its counters (heartbeat and health, E2E failures per sensor);
* the variables, one line each (voted, faded, quality, input and consolidated
  validities, what is out and why), paged when they do not fit;
* the selected variable's lanes: value, input validity, consolidated validity,
  in the vote or not and why (the role table's words, :mod:`.lanes`), and a
  sparkline of the last seconds, one for each lane and one for the voted value,
  on one scale;
* the events, newest first, as many as the rows left allow;
* the keys, or the Reset dialogue.

``height=None`` lays out a snapshot (``--once``): every variable with its lanes,
no paging.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rich.console import Console
from rich.text import Text

from gateway.tools.monitor.lanes import LaneView, bucket, sparkline
from gateway.tools.monitor.model import VariableView, View

#: from this width on, reasons carry their paper section
WIDE = 110
#: rows of the events list at the least, when the variables must be paged
MIN_EVENTS = 3

OK, BAD, WARN, DIM = "green", "bold red", "yellow", "dim"

#: the status roles in the order of the counters line, with their short words
COUNTER_WORDS: tuple[tuple[str, str], ...] = (
    ("cycles", "cycles"),
    ("overruns", "overruns"),
    ("late_cycles", "late"),
    ("missed_deadlines", "skipped"),
    ("bus_errors", "bus errors"),
    ("frames_rejected", "rejected"),
    ("tx_errors", "tx errors"),
    ("frames_shed", "shed"),
    ("backlog_cycles", "backlog"),
    ("disconnects", "disconnects"),
    ("bus_off", "bus-off"),
    ("bus_off_count", "bus-offs"),
    ("record_dropped", "record drops"),
    ("e2e_failures", "E2E failures"),
    ("min_quality", "min quality"),
)


@dataclass
class Screen:
    """What the user chose: the selected variable, pause, the line of the Reset dialogue."""

    source: str = ""
    origin: float = 0.0  # times are shown as seconds from this
    selected: int = 0
    paused: bool = False
    note: str = ""  # the Reset dialogue, or another message for the footer
    note_style: str = ""
    ended: str = ""  # the log ended (and how)
    per_page: int = 1  # variables on a page, as the newest layout had it (PgUp/PgDn)


def _num(x: float | None, width: int = 7) -> str:
    return "—".rjust(width) if x is None or x != x else f"{x:{width}.2f}"


def _bit(x: bool | None) -> tuple[str, str]:
    if x is None:
        return "·", DIM
    return ("1", OK) if x else ("0", BAD)


def _bits(values: Sequence[bool | None]) -> Text:
    t = Text()
    for x in values:
        t.append(*_bit(x))
    return t


def _pack(items: Sequence[Text], width: int, indent: str = "  ") -> list[Text]:
    """Items on as few lines as fit ``width``, two spaces apart."""
    lines: list[Text] = []
    cur = Text(indent)
    for item in items:
        if len(cur) > len(indent) and len(cur) + 2 + len(item) > width:
            lines.append(cur)
            cur = Text(indent)
        if len(cur) > len(indent):
            cur.append("  ")
        cur.append_text(item)
    if len(cur) > len(indent):
        lines.append(cur)
    return lines


def gateway_lines(view: View, width: int) -> list[Text]:
    """The gateway: alive or silent, the heartbeat's age, the counters that are there."""
    gw = view.gateway
    head = Text("gateway ")
    if gw.period_s is None:
        head.append("sends no heartbeat (status_every 0 or no status message)", DIM)
    elif gw.silent:
        age = f"{gw.age_s:.2f} s" if gw.age_s is not None else "never heard"
        head.append(f"SILENT (no heartbeat for 3 periods; last: {age})", BAD)
    else:
        head.append("alive", OK)
        head.append(f"  heartbeat {1e3 * (gw.age_s or 0.0):.0f} ms ago", DIM)
    if gw.mode:
        head.append(f"  mode {gw.mode}")
    if gw.restarts:
        head.append(f"  restarts {gw.restarts}", WARN)
    if gw.silences:
        head.append(f"  silences {gw.silences}", WARN)
    items = []
    for role, words in COUNTER_WORDS:
        if role in gw.counters:
            x = gw.counters[role]
            bad = x > 0 and role not in ("cycles", "min_quality")
            items.append(Text(f"{words} {x}", BAD if bad else ""))
    for name, signal, state, counts in gw.e2e:
        failed = {k: x for k, x in counts.items() if x}
        if failed or state not in ("ok", "not received"):
            words = " ".join(f"{k} {x}" for k, x in failed.items())
            items.append(Text(f"E2E {name} S{signal} {state} {words}".rstrip(), BAD))
    return [head, *_pack(items, width)]


def variable_line(v: VariableView, selected: bool, width: int) -> Text:
    """One variable in the list: voted, faded, quality, input/consolidated validities, faults."""
    t = Text("> " if selected else "  ", "bold" if selected else "")
    t.append(f"{v.name:<12.12} ", "bold" if selected else "")
    if not v.heard:
        t.append("no output frame yet", DIM)
        return t
    t.append(_num(v.voted))
    t.append(_num(v.faded, 8))
    q = v.quality
    t.append(f"  Q{q if q is not None else '?'}", OK if q == 4 else (WARN if q else BAD))
    t.append("  ")
    t.append_text(_bits([lane.input_valid for lane in v.lanes]))
    t.append("  ")
    t.append_text(_bits([lane.valid for lane in v.lanes]))
    faults = v.faults
    t.append("  ")
    t.append(", ".join(faults) if faults else "ok", BAD if faults else OK)
    if v.reset:
        t.append("  RESET", WARN)
    return t


def _lane(lane: LaneView, wide: bool, value_width: int) -> Text:
    t = Text(f"  S{lane.signal} ")
    t.append("   none" if lane.value != lane.value else f"{lane.value:{value_width}.2f}")
    t.append("  in ")
    t.append(*_bit(lane.input_valid))
    t.append(" valid ")
    t.append(*_bit(lane.valid))
    t.append("  ")
    if lane.valid is None:
        t.append("—", DIM)
    elif lane.voted:
        t.append("voted", OK)
    else:
        t.append("OUT", BAD)
    if lane.reasons:
        t.append(": " if not lane.voted else " ", "")
        style = BAD if not lane.voted else WARN
        t.append(", ".join(r.words(sections=wide) for r in lane.reasons), style)
    return t


def detail_lines(v: VariableView, width: int, origin: float) -> list[Text]:
    """The selected variable: its head, a line per lane and one for the voted value, each
    with its sparkline (the last seconds of the trend, one scale for all five)."""
    wide = width >= WIDE
    head = Text(f"{v.name}", "bold")
    if v.unit:
        head.append(f" [{v.unit}]")
    head.append(f"  voted {_num(v.voted, 0)} faded {_num(v.faded, 0)} quality ")
    head.append(str(v.quality) if v.quality is not None else "—")
    split = "confirmed" if v.split_confirmed else ("suspected" if v.split_suspected else "no")
    head.append("  split ")
    head.append(split, BAD if v.split_confirmed else (WARN if v.split_suspected else ""))
    if v.reset_at is not None:
        head.append(f"  Reset applied at {v.reset_at - origin:.2f} s", WARN)
    if v.missed:
        head.append(f"  {v.missed} output frames missed", WARN)
    spark = max(10, min(60, width // 4))
    text_width = width - spark - 1
    lo, hi = v.trend.range()
    span = v.trend.t1 - v.trend.t0
    lines = [head]
    rows = [
        (_lane(lane, wide, 7), lane_series)
        for lane, lane_series in zip(v.lanes, v.trend.lanes, strict=True)
    ]
    voted = Text("  voted " + _num(v.voted), "bold")
    rows.append((voted, v.trend.voted))
    for text, series in rows:
        text.truncate(text_width, overflow="ellipsis", pad=True)
        xs = bucket([p[0] for p in series], [p[1] for p in series], v.trend.t0, v.trend.t1, spark)
        text.append(" ")
        text.append(sparkline(xs, lo, hi), "cyan")
        lines.append(text)
    if lo == lo:
        scale = Text(f"  trend: last {span:.0f} s, {lo:.2f} .. {hi:.2f}", DIM)
        lines.append(scale)
    return lines


def event_lines(view: View, origin: float, n: int | None) -> list[Text]:
    out = []
    for e in view.events[:n] if n is not None else view.events:
        style = (
            BAD
            if e.state in ("declared", "lost", "silent")
            else (OK if e.state in ("cleared", "restored", "back") else WARN)
        )
        line = Text(f"  {e.t - origin:9.2f} s  ")
        line.append(e.words(), style)
        out.append(line)
    return out or [Text("  none yet", DIM)]


def footer(view: View, screen: Screen, name: str) -> Text:
    if screen.note:
        return Text(screen.note, screen.note_style or "bold")
    t = Text("q quit  space pause  ↑↓ select  PgUp/PgDn page  ", DIM)
    t.append(f"r Reset {name}", DIM)
    bus = view.bus
    t.append(f"   frames {bus.frames}")
    if bus.unknown:
        t.append(f"  unknown ids {bus.unknown}", DIM)
    if bus.bad:
        worst = ", ".join(f"{k} {x}" for k, x in bus.undecodable.items())
        t.append(f"  UNDECODABLE {bus.bad} ({worst})", BAD)
    return t


def title(view: View, screen: Screen) -> Text:
    t = Text("quadvote monitor", "bold")
    t.append(f"  {screen.source}  t {view.t - screen.origin:.2f} s")
    if screen.paused:
        t.append("  PAUSED (capture goes on)", "reverse")
    if screen.ended:
        t.append(f"  {screen.ended}", WARN)
    return t


def lines(view: View, screen: Screen, width: int, height: int | None) -> list[Text]:
    """The screen, at most ``height`` rows (None: a snapshot, all of it) of ``width``."""
    n = len(view.variables)
    sel = min(max(screen.selected, 0), n - 1) if n else 0
    top = [title(view, screen), *gateway_lines(view, width)]
    if height is None:
        out = [*top, Text("variables", "bold")]
        out += [variable_line(v, False, width) for v in view.variables]
        for v in view.variables:
            out += detail_lines(v, width, screen.origin)
        out.append(Text("events (newest first)", "bold"))
        out += event_lines(view, screen.origin, 20)
        out.append(_bus_line(view))
    else:
        detail = detail_lines(view.variables[sel], width, screen.origin) if n else []
        fixed = len(top) + 1 + len(detail) + 1 + 1  # + the two heads and the footer
        room = max(height - fixed, 2)
        per_page = max(1, min(n, room - MIN_EVENTS)) if n > room - MIN_EVENTS else max(n, 1)
        pages = max(1, -(-n // per_page))
        screen.per_page = per_page
        page = sel // per_page
        first = page * per_page
        shown = view.variables[first : first + per_page]
        head = Text(f"  {'variable':<12} ", "bold")
        head.append(f"{'voted':>7}{'faded':>8}   Q  in    valid faults", DIM)
        if pages > 1:
            head.append(f"  (page {page + 1}/{pages}, PgUp/PgDn)", "bold")
        out = [*top, head]
        out += [variable_line(v, first + k == sel, width) for k, v in enumerate(shown)]
        out += detail
        left = height - len(out) - 2
        out.append(Text("events (newest first)", "bold"))
        out += event_lines(view, screen.origin, max(left, 0))[: max(left, 0)]
        name = view.variables[sel].name if n else ""
        out = [*out[: height - 1], footer(view, screen, name)]
    for line in out:
        line.no_wrap = True
        line.truncate(width, overflow="ellipsis")
    return out if height is None else out[:height]


def _bus_line(view: View) -> Text:
    bus = view.bus
    t = Text(
        f"monitor: {bus.frames} frames ({bus.inputs} inputs, {bus.outputs} outputs, "
        f"{bus.status} status), {bus.unknown} of other ids, {bus.error_frames} error frames"
    )
    if bus.bad:
        t.append(
            f", {bus.bad} undecodable: "
            + ", ".join(f"{k} {x}" for k, x in bus.undecodable.items()),
            BAD,
        )
    return t


def snapshot(view: View, screen: Screen, width: int = 100, color: bool = False) -> str:
    """``--once``: the whole view as text (ANSI colours only with ``color``)."""
    import io

    buf = io.StringIO()
    console = Console(
        file=buf,
        width=width,
        color_system="standard" if color else None,
        force_terminal=color,
        highlight=False,
        emoji=False,
        legacy_windows=False,
    )
    for line in lines(view, screen, width, None):
        console.print(line, soft_wrap=False, crop=True)
    return buf.getvalue()
