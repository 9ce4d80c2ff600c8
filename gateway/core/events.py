"""Fault events: what changed in the voter's output from one step to the next.

Each step's :class:`~gateway.voter.VoterOutput` is compared with the previous one
(the first with the power-on state: all valid, no fault) and every change becomes a
:class:`FaultEvent`, as do the step's Reset decisions and the lanes whose E2E verdict
changed. The record, the CSV and the demo take them as they are, so the comparison
lives in one place, apart from the pipeline's frames and samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from operator import attrgetter
from typing import Any

import numpy as np

from gateway.canbus.e2e import REASONS, Reason
from gateway.core.reset import ResetDecision
from gateway.voter.roles import EVENT_ROLES, VALIDITY_EVENTS

#: the roles whose changes are fault events (the VoterOutput attribute is the event kind):
#: those of each lane, then those of a variable, in the order of the role table
LANE_EVENTS = tuple(r for r in EVENT_ROLES if r.lanes)
VARIABLE_EVENTS = tuple(r for r in EVENT_ROLES if not r.lanes)


@dataclass(frozen=True)
class FaultEvent:
    """A fault declared or cleared, a validity lost or restored, or a Reset applied."""

    t: float  # the caller's clock at the step
    variable: str
    signal: int | None  # 1..4, None for per-variable kinds
    kind: str  # a role with events (valid, miscompare, ... reacquired), or reset
    state: str  # the role's event states (declared/cleared, lost/restored, restarted);
    #             applied or refused for reset
    detail: str = ""  # reset: the source, and the reason of a refusal


class FaultDiff:
    """The previous step's fault indications of ``names``' variables, and what a step
    changed of them."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = names
        self.prev_all, self.prev = _initial_output(len(names))
        self._cur_all = np.empty_like(self.prev_all)
        self._cur_signals = self._cur_all[:, : 4 * len(LANE_EVENTS)]

    def events(self, t: float, out: Any, decisions: list[ResetDecision]) -> list[FaultEvent]:
        """The step's Reset decisions, then every indication of ``out`` that changed."""
        names = self.names
        events: list[FaultEvent] = []
        for d in decisions:
            if d.accepted:
                events.append(FaultEvent(t, names[d.variable], None, "reset", "applied", d.source))
            else:
                detail = f"{d.source}: {d.reason}"
                events.append(FaultEvent(t, names[d.variable], None, "reset", "refused", detail))
        # every compared kind side by side (the layout of ``self.prev_all``): one
        # comparison for the whole step, the kinds are walked only when something changed
        cur = self._cur_all
        np.concatenate(_PER_LANE(out), axis=1, out=self._cur_signals, casting="unsafe")
        j = self._cur_signals.shape[1]
        for role in VARIABLE_EVENTS:
            cur[:, j] = getattr(out, role.name)
            j += 1
        prev_all = self.prev_all
        if cur.tobytes() == prev_all.tobytes():  # bools: 0 or 1 bytes
            return events
        prev = self.prev
        j = 0
        for role in LANE_EVENTS:
            on, off = role.events  # type: ignore[misc]
            a = cur[:, j : j + 4]
            j += 4
            changed = a != prev[role.name]
            if changed.any():
                for v, i in zip(*np.nonzero(changed), strict=True):
                    state = on if a[v, i] else off
                    if state is not None:
                        events.append(FaultEvent(t, names[v], int(i) + 1, role.name, state))
        for role in VARIABLE_EVENTS:
            on, off = role.events  # type: ignore[misc]
            a = cur[:, j]
            j += 1
            changed = a != prev[role.name]
            if changed.any():
                for v in np.flatnonzero(changed).tolist():
                    state = on if a[v] else off
                    if state is not None:  # a one-cycle indication: its fall is no event
                        events.append(FaultEvent(t, names[v], None, role.name, state))
        prev_all[...] = cur  # the views in self.prev follow
        return events


def e2e_events(
    t: float,
    names: Sequence[str],
    verdict: np.ndarray,
    prev: np.ndarray,
    counts: np.ndarray,
) -> list[FaultEvent]:
    """A lane whose E2E verdict changed since the last step: ``failed`` with the reason,
    or ``passed`` with the counts per reason since start (the record keeps them).
    ``prev`` (the verdicts at the last step) takes ``verdict``."""
    events = []
    for v, i in zip(*np.nonzero(verdict != prev), strict=True):
        reason = int(verdict[v, i])
        if reason:
            events.append(FaultEvent(t, names[v], int(i) + 1, "e2e", "failed", REASONS[reason]))
        else:
            counts_text = ", ".join(
                f"{REASONS[r]} {int(counts[v, i, r])}" for r in range(1, len(Reason))
            )
            events.append(FaultEvent(t, names[v], int(i) + 1, "e2e", "passed", counts_text))
    prev[...] = verdict
    return events


#: the per-lane event roles of a VoterOutput, side by side
_PER_LANE = attrgetter(*(r.name for r in LANE_EVENTS))


def _initial_output(n: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The voter's power-on state (docs/voter.md): all valid, no fault indicated.

    One (n, 4 per lane event role + 1 per variable event role) bool array in the
    order of :data:`LANE_EVENTS` then :data:`VARIABLE_EVENTS`, and a view of it per
    role ((n, 4) or (n,)). A validity starts at 1, a fault indication at 0.
    """
    width = 4 * len(LANE_EVENTS) + len(VARIABLE_EVENTS)
    every = np.zeros((n, width), dtype=bool)
    prev: dict[str, np.ndarray] = {}
    j = 0
    for role in (*LANE_EVENTS, *VARIABLE_EVENTS):
        view = every[:, j : j + 4] if role.lanes else every[:, j]
        j += 4 if role.lanes else 1
        view[...] = role.events == VALIDITY_EVENTS
        prev[role.name] = view
    return every, prev
