"""The status frames the gateway sends: the heartbeat and health messages (``status``)
with the table of their roles, and the E2E status frame (``e2e_status``).

:data:`STATUS_ROLES` is the one list of what a status signal can carry; ``quadvote
dbc`` lays the generated frames out from it and the codec packs them by it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from gateway.files.config.buses import read_bus_names
from gateway.files.config.outputs import OutputSignal
from gateway.files.config.values import dbc_name, optional_frame_id
from gateway.files.schema import Section

if TYPE_CHECKING:
    from gateway.files.config.variables import VariableConfig


@dataclass(frozen=True)
class StatusRole:
    """One signal of the status frame: its config key, default name ``<prefix>_<suffix>``,
    the width ``quadvote dbc`` gives it, whether it wraps modulo its range (the others
    saturate at their maximum), what it counts (the DBC comment) and its value table.
    ``generated``: ``quadvote dbc`` makes it unless switched off (the others only when the
    config names them: the defaults fill one classic frame)."""

    name: str
    suffix: str
    bits: int
    wraps: bool
    text: str
    choices: tuple[tuple[int, str], ...] = ()
    generated: bool = True


#: the status frame's roles, in the order ``quadvote dbc`` lays them out
STATUS_ROLES: tuple[StatusRole, ...] = (
    StatusRole("cycles", "Cycle", 16, True, "Voting cycles since start (wraps)."),
    StatusRole("overruns", "Overruns", 8, False, "Cycles whose work overran the next deadline."),
    StatusRole(
        "late_cycles", "LateCycles", 8, False, "Cycles started later than the lateness limit."
    ),
    StatusRole("bus_errors", "BusErrors", 8, False, "CAN error frames received."),
    StatusRole(
        "frames_rejected",
        "FramesRejected",
        8,
        False,
        "Input frames rejected: wrong length, undecodable, remote.",
    ),
    StatusRole("tx_errors", "TxErrors", 8, False, "Output frames not sent (queue full, timeout)."),
    StatusRole(
        "bus_off",
        "BusOff",
        1,
        False,
        "Controller is bus-off, or reported bus-off since the previous status frame.",
        ((0, "BusOn"), (1, "BusOff")),
    ),
    StatusRole(
        "mode", "Mode", 1, False, "Voting trigger mode.", ((0, "Timer"), (1, "FrameTriggered"))
    ),
    StatusRole("min_quality", "MinQuality", 3, False, "Lowest quality over all voted variables."),
    StatusRole(
        "e2e_failures",
        "E2EFailures",
        8,
        False,
        "Input frames that failed their E2E check (CRC, counter).",
        generated=False,
    ),
    StatusRole(
        "missed_deadlines",
        "SkippedDeadlines",
        8,
        False,
        "Cycle slots skipped because the work of an earlier one overran.",
        generated=False,
    ),
    StatusRole(
        "record_dropped",
        "RecordDropped",
        8,
        False,
        "Record entries not in the record at its path: lost to a full queue, or held "
        "while the record was gone.",
        generated=False,
    ),
    StatusRole(
        "disconnects",
        "Disconnects",
        8,
        False,
        "Outages of the bus interface (one per outage, however long).",
        generated=False,
    ),
    StatusRole(
        "frames_shed",
        "FramesShed",
        16,
        False,
        "Input frames dropped undecoded: more arrived than a cycle could decode.",
        generated=False,
    ),
    StatusRole(
        "backlog_cycles",
        "BacklogCycles",
        8,
        False,
        "Cycles that voted on time with input frames still queued.",
        generated=False,
    ),
    StatusRole(
        "bus_off_count",
        "BusOffCount",
        8,
        False,
        "Bus-off reports of the CAN controller.",
        generated=False,
    ),
)
#: a config may put the status roles in one message or two (the heartbeat, the health frame)
MAX_STATUS_MESSAGES = 2
#: status roles whose value wraps modulo the signal's range (the others saturate)
WRAPPING_STATUS = frozenset(r.name for r in STATUS_ROLES if r.wraps)


@dataclass(frozen=True)
class StatusConfig:
    message: str
    signals: tuple[OutputSignal, ...]  # role in STATUS_ROLES, lane None
    key: str  # "status", or "status[i]" when the config lists them
    frame_id: int | None = None
    prefix: str = "QV"
    #: the roles ``quadvote dbc`` gives a signal of this message when it generates it
    generated: frozenset[str] = frozenset(r.name for r in STATUS_ROLES if r.generated)
    buses: tuple[str, ...] | None = None  # sent on these buses; None: every bus


@dataclass(frozen=True)
class PagedFrameConfig:
    """A multiplexed status frame, one page per subject: the E2E status frame (docs/e2e.md:
    a page per protected sensor, the newest verdict and the counts per reason) and the bus
    status frame (docs/config.md: a page per redundant bus).

    ``explicit``: the config names it (then the DBC must have it); otherwise it is the
    default (a config with protected inputs, with two or more buses), sent when the DBC
    has it.
    """

    message: str
    prefix: str  # the page number signal is <prefix>_E2EPage, <prefix>_BusPage
    key: str
    frame_id: int | None = None
    explicit: bool = True


E2EStatusConfig = PagedFrameConfig
BusStatusConfig = PagedFrameConfig


def parse_status(top: Section) -> tuple[StatusConfig, ...]:
    """``status``: one status message (a name or ``{message, prefix, frame_id, signals}``),
    or a list of one or two such: the heartbeat, then the health frame.

    Every role of :data:`STATUS_ROLES` is on at most one signal. A role a message's
    ``signals`` names is on that message; a role no message names is on its home: the
    heartbeat for the heartbeat roles (``generated``), the second message for the rest
    (the first when there is only one); ``null`` switches it off there.
    """
    value = top.raw("status", None)
    if value is None:
        return ()
    if isinstance(value, list):
        if not 1 <= len(value) <= MAX_STATUS_MESSAGES:
            raise top.fail(
                "status", "must list one or two status messages (the heartbeat, then health)",
                value,
            )  # fmt: skip
        items = [(v, f"status[{i}]") for i, v in enumerate(value)]
    else:
        items = [(value, "status")]
    # (section, message, prefix, frame_id, signals section, explicit names)
    parsed: list[tuple[Section, str, str, int | None, Section, dict[str, str | None]]] = []
    buses: list[tuple[str, ...] | None] = []
    named: dict[str, str] = {}  # role -> the key that put it on a signal
    for raw, key in items:
        s = Section({"message": raw} if isinstance(raw, str) else raw, key, top.source)
        message = dbc_name(s, "message")
        prefix = dbc_name(s, "prefix", "QV")
        names = s.section("signals", {})
        explicit: dict[str, str | None] = {}
        for role in STATUS_ROLES:
            if not names.has(role.name):
                continue
            name = None if names.raw(role.name) is None else dbc_name(names, role.name)
            explicit[role.name] = name
            if name is not None:
                where = names.key_path(role.name)
                if role.name in named:
                    raise names.fail(
                        role.name,
                        f"{role.name} is already on a signal ({named[role.name]}): "
                        "a status role goes on one signal",
                        name,
                    )
                named[role.name] = where
        names.done()
        frame_id = optional_frame_id(s)
        buses.append(read_bus_names(s))
        s.done()
        for earlier in parsed:
            if earlier[1] == message:
                raise s.fail("message", f"is also {earlier[0].path}.message", message)
        parsed.append((s, message, prefix, frame_id, names, explicit))
    out = []
    for i, (s, message, prefix, frame_id, names, explicit) in enumerate(parsed):
        signals, generated = [], set()
        for role in STATUS_ROLES:
            home = 0 if role.generated or len(parsed) == 1 else 1
            if role.name in explicit:
                name = explicit[role.name]
                if name is None:
                    continue
                generated.add(role.name)
                signals.append(
                    OutputSignal(role.name, None, name, False, True, names.key_path(role.name))
                )
            elif i == home and role.name not in named:
                if role.generated or i > 0:
                    generated.add(role.name)
                name = f"{prefix}_{role.suffix}"
                signals.append(
                    OutputSignal(role.name, None, name, False, False, names.key_path(role.name))
                )
        out.append(
            StatusConfig(
                message, tuple(signals), s.path, frame_id, prefix, frozenset(generated), buses[i]
            )
        )
    return tuple(out)


def _paged_frame(
    top: Section, key: str, default: str | None, prefix: str
) -> PagedFrameConfig | None:
    """``key``: a message name or ``{message, prefix, frame_id}``; null: none. Left out:
    ``<prefix>_<default>`` (sent when the DBC has it), or none when ``default`` is None."""
    if not top.has(key):
        return None if default is None else PagedFrameConfig(
            f"{prefix}_{default}", prefix, key, None, False
        )  # fmt: skip
    value = top.raw(key)
    if value is None:
        return None
    s = Section({"message": value} if isinstance(value, str) else value, key, top.source)
    message = dbc_name(s, "message")
    frame_prefix = dbc_name(s, "prefix", "QV")
    frame_id = optional_frame_id(s)
    s.done()
    return PagedFrameConfig(message, frame_prefix, key, frame_id, True)


def parse_bus_status(
    top: Section, status: StatusConfig | None, buses: int
) -> PagedFrameConfig | None:
    """``bus_status``: the bus status frame; left out, a config with two or more buses has
    ``<status prefix>_BusStatus``, sent when the DBC has it (``quadvote dbc`` makes it)."""
    prefix = status.prefix if status is not None else "QV"
    return _paged_frame(top, "bus_status", "BusStatus" if buses > 1 else None, prefix)


def parse_e2e_status(
    top: Section, status: StatusConfig | None, variables: list[VariableConfig]
) -> E2EStatusConfig | None:
    """``e2e_status``: a message name or ``{message, prefix, frame_id}``; null: none. Left
    out, a config with protected inputs has ``<status prefix>_E2EStatus``, sent when the
    DBC has it (``quadvote dbc`` makes it)."""
    from gateway.canbus.e2e import E2E_MAX_VARIABLES

    protected = any(s.e2e is not None for v in variables for s in v.sensors)
    prefix = status.prefix if status is not None else "QV"
    cfg = _paged_frame(top, "e2e_status", "E2EStatus" if protected else None, prefix)
    if cfg is None or not cfg.explicit:
        return cfg
    if not protected:
        value = top.raw("e2e_status")
        raise top.fail("e2e_status", "needs E2E-protected inputs (e2e: on a variable)", value)
    protected_vars = [v for v in variables if any(x.e2e is not None for x in v.sensors)]
    if variables.index(protected_vars[-1]) >= E2E_MAX_VARIABLES:
        raise top.fail(
            "e2e_status",
            f"pages tell apart the first {E2E_MAX_VARIABLES} variables only: put the protected "
            "ones first",
        )
    return cfg
