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

import dataclasses

from gateway.tools.demo.timeline import Cycle, Timeline
from gateway.tools.monitor.lanes import (
    FLAGGED,
    LANE_REASONS,
    VALID,
    VARIABLE_REASONS,
    LaneView,
    Reason,
    flag_reasons,
    healing,
    held,
    label,
)
from gateway.voter.roles import BY_NAME

__all__ = [
    "BY_NAME",
    "FLAGGED",
    "LANE_REASONS",
    "VALID",
    "VARIABLE_REASONS",
    "LaneStatus",
    "Reason",
    "label",
    "lane_status",
]

#: the demo's lane is the monitor's (gateway.tools.monitor.lanes): one view of a lane
LaneStatus = LaneView


def lane_status(cycle: Cycle, timeline: Timeline, v: int, i: int) -> LaneStatus:
    """What lane ``i`` of variable ``v`` did in ``cycle``, and why."""
    out = cycle.out

    def bit(role: str, lane: int | None) -> bool:
        flags = getattr(out, role)
        return bool(flags[v] if lane is None else flags[v, lane])

    reasons = flag_reasons(bit, i)
    cause = timeline.cause(v, i)
    if cause is not None and cause.partner is not None and not cause.own:
        reasons = [
            dataclasses.replace(r, detail=f"two-valid rule, with S{cause.partner}")
            if r.name == "miscompare"
            else r
            for r in reasons
        ]
    valid = bool(out.valid[v, i])
    back = ""
    if not valid:
        cleared = timeline.cleared_at(v, i)
        heal = timeline.config.variables[v].params.consolidation.healing_s
        back = "" if cleared is None else f"back at {cleared + heal:.2f} s"
    for extra in (
        healing(reasons, valid, back),
        held(
            bool(cycle.valid_in[v, i]),
            "timed out" if bool(cycle.bit[v, i]) else "validity bit 0",
        ),
    ):
        if extra is not None:
            reasons.append(extra)
    return LaneView(
        i + 1,
        float(cycle.values[v, i]),
        bool(out.used[v, i]),
        tuple(reasons),
        bool(cycle.valid_in[v, i]),
        valid,
    )
