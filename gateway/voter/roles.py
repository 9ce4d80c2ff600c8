"""The one table of output roles: every value the gateway can send for a voted variable.

Each row is one role: a :class:`~gateway.voter.bank.VoterOutput` field (in the
field order, which is also the column order of the per-cycle CSV), or one of the
two roles the gateway adds to the output frame (``reset``, ``counter``). The
config keys of ``output``, the default DBC signal names, the output matrix of
the encoder, the CSV columns, the fault events and the frames ``quadvote dbc``
writes are all derived from this table, as python-can derives its interface
names from one registry: adding a fault bit means adding its VoterOutput field
and one row here.

Pure data: imported by the voter package, so it imports nothing but the standard
library.
"""

from __future__ import annotations

from dataclasses import dataclass

#: role kinds: a physical value in the variable's unit, the quality 0..4, one bit,
#: the frame's rolling counter
VALUE, QUALITY, FLAG, COUNTER = "value", "quality", "flag", "counter"
#: the states of the fault events of a role: a validity is lost and restored,
#: a fault is declared and cleared
VALIDITY_EVENTS = ("restored", "lost")
FAULT_EVENTS = ("declared", "cleared")
#: a one-cycle indication: an event when it rises, none when it falls
RESTART_EVENTS: tuple[str, None] = ("restarted", None)


@dataclass(frozen=True)
class Role:
    """One output role.

    ``lanes``: one value per lane (an ``(B, 4)`` field, config lists of four
    signal names, CSV columns ``<name>1..4``) or one per variable. ``suffix``
    names the default DBC signal ``<prefix>_<suffix>`` (``<prefix>_<suffix><n>``
    for lane n). ``required``: every output message must carry it.
    ``generated``: ``quadvote dbc`` makes a signal for it unless the config
    switches it off (the others only when the config names them). ``events``:
    the (on, off) states of the fault events a change makes, None for none (an off
    state None: a rise is an event, a fall is none).
    """

    name: str
    kind: str
    lanes: bool
    suffix: str
    required: bool
    generated: bool
    events: tuple[str, str | None] | None
    source: str  # "voter": a VoterOutput field; "gateway": added by the gateway
    text: str  # what it is (DBC comments, docs); "{lane}" stands for the lane number
    section: str  # the section of the paper that defines it, "" for the others


# fmt: off
ROLES: tuple[Role, ...] = (
    Role("voted", VALUE, False, "Voted", True, True, None, "voter",
         "Voted value", "2.5"),
    Role("faded", VALUE, False, "Faded", False, True, None, "voter",
         "Voted value after the fading transition", "2.6"),
    Role("quality", QUALITY, False, "Quality", True, True, None, "voter",
         "Number of signals used in the voted value", "2.5"),
    Role("valid", FLAG, True, "Valid", True, True, VALIDITY_EVENTS, "voter",
         "Consolidated validity of lane {lane}", "2.4"),
    Role("inst", FLAG, True, "Inst", False, False, None, "voter",
         "Instantaneous miscompare of lane {lane} (left out of this cycle's vote)", "2.3.2"),
    Role("miscompare", FLAG, True, "Miscompare", False, True, FAULT_EVENTS, "voter",
         "Persistent miscompare fault of lane {lane}", "2.3.2"),
    Role("range", FLAG, True, "Range", False, True, FAULT_EVENTS, "voter",
         "Out-of-range fault of lane {lane}", "2.3.3"),
    Role("flagged", FLAG, True, "Flagged", False, True, FAULT_EVENTS, "voter",
         "Flagged fault of lane {lane}", "2.3.1"),
    Role("osc_possible", FLAG, True, "OscPossible", False, False, FAULT_EVENTS, "voter",
         "Possible oscillatory fault of lane {lane}", "2.3.4"),
    Role("osc", FLAG, True, "Osc", False, True, FAULT_EVENTS, "voter",
         "Oscillatory fault of lane {lane}", "2.3.4"),
    Role("split_suspected", FLAG, False, "SplitSuspected", False, True, FAULT_EVENTS, "voter",
         "2-by-2 split suspected: voted value held", "2.3.5"),
    Role("split_confirmed", FLAG, False, "SplitConfirmed", False, True, FAULT_EVENTS, "voter",
         "2-by-2 split confirmed: all failed until Reset", "2.3.5"),
    Role("reacquired", FLAG, False, "Reacquired", False, False, RESTART_EVENTS, "voter",
         "Re-acquisition after a total outage: restarted as at power-on (R-D-21)", ""),
    Role("reset", FLAG, False, "Reset", False, True, None, "gateway",
         "Reset applied in this cycle", ""),
    Role("counter", COUNTER, False, "Counter", False, True, None, "gateway",
         "Rolling counter, +1 per voting cycle", ""),
)
# fmt: on

#: VoterOutput fields that are not output roles: which signals this cycle's vote used
NOT_OUTPUTS = ("used",)

BY_NAME: dict[str, Role] = {r.name: r for r in ROLES}
#: the roles the voter computes (VoterOutput fields, in field order)
VOTER_ROLES = tuple(r for r in ROLES if r.source == "voter")
#: the roles whose changes are fault events, in event order
EVENT_ROLES = tuple(r for r in ROLES if r.events is not None)
#: the fault indications proper (declared/cleared), as a monitor lists them
FAULT_ROLES = tuple(r for r in ROLES if r.events == FAULT_EVENTS)


def columns(role: Role) -> tuple[str, ...]:
    """The CSV column names of a role: ``valid1..valid4`` or ``voted``."""
    if role.lanes:
        return tuple(f"{role.name}{i}" for i in (1, 2, 3, 4))
    return (role.name,)


def describe(role: Role, lane: int | None = None) -> str:
    """One sentence for a DBC comment: what the signal carries and where the paper defines it."""
    text = role.text.replace("{lane}", str(lane + 1 if lane is not None else ""))
    return f"{text} (paper {role.section})." if role.section else f"{text}."
