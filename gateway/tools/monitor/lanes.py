"""One lane as a view shows it, from the role table: the piece the demo and the monitor share.

A view of the voter (the demo's, from the voter's own outputs; the monitor's,
from the output frames on the bus) says per lane what the sensor sent, whether
its input was valid, whether the voter holds it valid, and why not: the flag
roles of :mod:`gateway.voter.roles`, each with its words and the paper section
that defines it. :func:`flag_reasons` reads them through one callable, so a fault
bit added to the table shows in both views, with nothing to change here.

:func:`lane_text` and :func:`sparkline` are the words and the small chart of
both views.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from gateway.voter.roles import BY_NAME, FLAG, RESTART_EVENTS, ROLES, Role

#: the flag roles of one lane the voter computes, but the validity itself
LANE_REASONS: tuple[Role, ...] = tuple(
    r for r in ROLES if r.kind == FLAG and r.lanes and r.source == "voter" and r.name != "valid"
)
#: the flag roles of a whole variable (they take every lane out of the vote; a restart
#: after an outage takes none out)
VARIABLE_REASONS: tuple[Role, ...] = tuple(
    r
    for r in ROLES
    if r.kind == FLAG and not r.lanes and r.source == "voter" and r.events != RESTART_EVENTS
)
VALID = BY_NAME["valid"]
FLAGGED = BY_NAME["flagged"]

#: one bit of an output role: (role name, lane 0..3 or None) -> the bit, None when the
#: source does not carry that role (an output frame without the signal)
BitOf = Callable[[str, "int | None"], "bool | None"]


def label(role: Role) -> str:
    """A role's words, short: "Instantaneous miscompare of lane {lane} (left out ...)"
    -> "instantaneous miscompare"."""
    text = role.text.replace(" of lane {lane}", "").split(" (")[0].split(":")[0]
    return text[:1].lower() + text[1:] if not text[1:2].isupper() else text


@dataclass(frozen=True)
class Reason:
    """One reason: its words, the paper section, and a detail of this cycle (or "")."""

    name: str  # the role's name, or "healing" / "held"
    text: str
    section: str
    detail: str = ""

    def words(self, sections: bool = True) -> str:
        out = self.text + (f" ({self.detail})" if self.detail else "")
        return out + (f" §{self.section}" if sections and self.section else "")


def flag_reasons(bit: BitOf, lane: int) -> list[Reason]:
    """The fault flags that are set for ``lane`` (0..3), then those of its variable, in the
    order of the role table."""
    out = [Reason(r.name, label(r), r.section) for r in LANE_REASONS if bit(r.name, lane)]
    out += [Reason(r.name, label(r), r.section) for r in VARIABLE_REASONS if bit(r.name, None)]
    return out


def healing(reasons: Sequence[Reason], valid: bool | None, detail: str = "") -> Reason | None:
    """*healing*: the consolidated validity (§2.4) is 0 with every fault cleared: the lane
    comes back after the healing time (None when that is not the state)."""
    faults = any(r.name != "inst" for r in reasons)
    if valid is False and not faults:
        return Reason("healing", "healing", VALID.section, detail)
    return None


def held(input_valid: bool | None, why: str) -> Reason | None:
    """*sample held*: the cycle's input validity is 0 (validity bit 0, or the sensor timed
    out): the voter holds the previous value (§2.3.1) and declares a flagged fault only
    when too few of the last cycles were valid."""
    if input_valid is False:
        return Reason("held", "sample held", FLAGGED.section, why)
    return None


@dataclass(frozen=True)
class LaneView:
    """One lane of one variable, as shown: a superset of the demo's ``LaneStatus``."""

    signal: int  # 1..4
    value: float  # the sensor's value (NaN: never heard)
    voted: bool  # in the vote (the demo: used; the monitor: valid and not instantaneous)
    reasons: tuple[Reason, ...]
    input_valid: bool | None = None  # None: no frame from the sensor yet
    valid: bool | None = None  # the consolidated validity; None: no output frame yet


def lane_text(s: LaneView, wide: bool) -> str:
    """The demo's lane line: ``S2  input    3.41  OUT: persistent miscompare §2.3.2``."""
    mark = "voted" if s.voted else "OUT"
    if s.reasons:
        words = ", ".join(r.words(sections=wide) for r in s.reasons)
        mark += f": {words}"
    value = "   none" if math.isnan(s.value) else f"{s.value:7.2f}"
    return f"  S{s.signal}  input {value}  {mark}"


#: the eight heights of a sparkline
BARS = "▁▂▃▄▅▆▇█"


def sparkline(series: Sequence[float], lo: float, hi: float) -> str:
    """One character per value, its height between ``lo`` and ``hi`` (a space for NaN);
    a flat range draws at mid height."""
    out = []
    span = hi - lo
    top = len(BARS) - 1
    for x in series:
        if x != x:  # NaN: nothing heard, or nothing voted
            out.append(" ")
        elif not span > 0:
            out.append(BARS[top // 2])
        else:
            k = round((min(max(x, lo), hi) - lo) / span * top)
            out.append(BARS[k])
    return "".join(out)


def bucket(
    times: Sequence[float], values: Sequence[float], t0: float, t1: float, n: int
) -> list[float]:
    """``values`` at ``times`` (increasing) in ``n`` equal buckets of ``[t0, t1)``: each the
    newest value of its bucket, NaN for an empty one (a gap shows as a gap)."""
    out = [math.nan] * n
    if n <= 0 or not t1 > t0:
        return out
    width = (t1 - t0) / n
    for t, x in zip(times, values, strict=True):
        k = int((t - t0) // width)
        if 0 <= k < n:
            out[k] = x
    return out
