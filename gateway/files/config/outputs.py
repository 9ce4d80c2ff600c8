"""A variable's ``output``: its message and the DBC signal of every output role.

Output signal names default to the bench DBC's convention, ``<prefix>_Voted``,
``<prefix>_Valid1`` ... with ``prefix`` the variable's name, so a DBC that follows
it needs only ``output: {message: ...}``. :class:`OutputSignal` also maps the status
frame's roles (gateway.files.config.status).
"""

from __future__ import annotations

from dataclasses import dataclass

from gateway.files.config.buses import read_bus_names
from gateway.files.config.e2e import E2EConfig, parse_e2e
from gateway.files.config.values import NAME_RE, dbc_name, optional_frame_id
from gateway.files.schema import Section
from gateway.voter.roles import ROLES


@dataclass(frozen=True)
class OutputSignal:
    """One output role (``valid`` of lane 2, ``voted`` ...) mapped to a DBC signal name.

    ``explicit`` tells whether the config named it (then it must exist in the DBC)
    or it is the default name (then, for an optional role, it may be absent).
    """

    role: str
    lane: int | None  # 0..3 for per-signal roles, None for per-variable ones
    name: str
    required: bool
    explicit: bool
    key: str


@dataclass(frozen=True)
class OutputConfig:
    message: str
    signals: tuple[OutputSignal, ...]
    key: str
    frame_id: int | None = None  # the id to generate it with and to expect; None: any
    e2e: E2EConfig | None = None  # protection of the output frames
    buses: tuple[str, ...] | None = None  # sent on these buses; None: every bus


def parse_output(s: Section, var_name: str) -> OutputConfig:
    """The output message and a signal name for every role of :data:`ROLES` it carries."""
    message = dbc_name(s, "message", f"{var_name}_Vote")
    prefix = dbc_name(s, "prefix", var_name)
    signals: list[OutputSignal] = []
    for role in ROLES:
        key, explicit = role.name, s.has(role.name)
        if explicit and s.raw(key) is None:
            if role.required:
                raise s.fail(key, "is required and cannot be null")
            continue
        if not role.lanes:
            name = dbc_name(s, key) if explicit else f"{prefix}_{role.suffix}"
            signals.append(OutputSignal(key, None, name, role.required, explicit, s.key_path(key)))
            continue
        if explicit:
            names = s.listing(key)
            if len(names) != 4 or not all(isinstance(n, str) and NAME_RE.match(n) for n in names):
                raise s.fail(key, "must list 4 signal names, one per lane", names)
        else:
            names = [f"{prefix}_{role.suffix}{i}" for i in (1, 2, 3, 4)]
        for lane, name in enumerate(names):
            path = f"{s.key_path(key)}[{lane}]"
            signals.append(OutputSignal(key, lane, name, role.required, explicit, path))
    frame_id = optional_frame_id(s)
    e2e = None
    if s.raw("e2e", None) is not None:
        section = s.section("e2e")
        e2e = parse_e2e(section, prefix, signal_keys=True)
        if e2e.profile == 0:
            raise section.fail("profile", "must be 1 or 2 for an output (alive has no CRC)")
    buses = read_bus_names(s)
    s.done()
    return OutputConfig(message, tuple(signals), s.path, frame_id, e2e, buses)
