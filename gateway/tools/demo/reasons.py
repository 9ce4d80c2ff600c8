"""Why a lane is out of the vote (or voted on a held sample), from the one role table.

The reasons are the flag roles of :mod:`gateway.voter.roles` (each with its words
and the paper section that defines it), so a fault bit added to the table shows
up here too. Three states have no flag of their own and are read from the roles
they follow from:

* *healing*: the consolidated validity (``valid``, §2.4) is 0 with every fault
  cleared: the lane comes back after the healing time;
* *sample held*: the input validity of the cycle is 0 (the frame's validity bit,
  or no fresh frame: the sensor timed out); the voter holds the previous value
  (§2.3.1, the section of the ``flagged`` role) and declares a flagged fault only
  when too few of the last cycles were valid;
* the two-valid rule, as the cause of a ``miscompare`` fault (§2.3.2), from the
  voter's state when it was declared (:class:`gateway.tools.demo.timeline.Cause`).
"""

from __future__ import annotations

from dataclasses import dataclass

from gateway.tools.demo.timeline import Cycle, Timeline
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


@dataclass(frozen=True)
class LaneStatus:
    signal: int  # 1..4
    value: float  # the value voted this cycle (before any hold)
    voted: bool  # used in this cycle's voted value
    reasons: tuple[Reason, ...]


def lane_status(cycle: Cycle, timeline: Timeline, v: int, i: int) -> LaneStatus:
    """What lane ``i`` of variable ``v`` did in ``cycle``, and why."""
    out = cycle.out
    reasons: list[Reason] = []
    for role in LANE_REASONS:
        if bool(getattr(out, role.name)[v, i]):
            detail = ""
            if role.name == "miscompare":
                cause = timeline.cause(v, i)
                if cause is not None and cause.partner is not None and not cause.own:
                    detail = f"two-valid rule, with S{cause.partner}"
            reasons.append(Reason(role.name, label(role), role.section, detail))
    for role in VARIABLE_REASONS:
        if bool(getattr(out, role.name)[v]):
            reasons.append(Reason(role.name, label(role), role.section))
    faults = bool(reasons) and any(r.name != "inst" for r in reasons)
    if not bool(out.valid[v, i]) and not faults:
        cleared = timeline.cleared_at(v, i)
        heal = timeline.config.variables[v].params.consolidation.healing_s
        detail = "" if cleared is None else f"back at {cleared + heal:.2f} s"
        reasons.append(Reason("healing", "healing", VALID.section, detail))
    if not bool(cycle.valid_in[v, i]):
        why = "timed out" if bool(cycle.bit[v, i]) else "validity bit 0"
        reasons.append(Reason("held", "sample held", FLAGGED.section, why))
    return LaneStatus(i + 1, float(cycle.values[v, i]), bool(out.used[v, i]), tuple(reasons))
