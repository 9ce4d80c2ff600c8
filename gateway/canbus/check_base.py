"""What every check of a config against its DBC shares: the report and the look-ups.

:class:`Report` collects the errors and warnings of :func:`gateway.canbus.check.check`.
:class:`CheckerBase` holds the state the groups of checks share (the report, the
frame ids seen as inputs and as outputs) and the look-ups that report what they
cannot find: a missing message or signal (and where it is instead), a frame too
long for the bus, a frame id other than the config's, a broken E2E header. The
groups themselves are :mod:`gateway.canbus.check_inputs` and
:mod:`gateway.canbus.check_outputs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from cantools.database.can import Database, Message, Signal

from gateway.canbus.dbc import (
    FD_LENGTHS,
    find_message,
    find_signal,
    format_frame_id,
    format_id,
    frame_key,
    strict_objections,
    suggest,
)
from gateway.canbus.e2e_profile import e2e_profile
from gateway.errors import DbcError
from gateway.files.config import E2EConfig, GatewayConfig


@dataclass(frozen=True)
class Problem:
    key: str
    text: str

    def __str__(self) -> str:
        return f"{self.key}: {self.text}" if self.key else self.text


@dataclass
class Report:
    """Every error and warning of a config against its DBC."""

    source: str
    errors: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)

    def error(self, key: str, text: str) -> None:
        """Record an error once (an inherited Reset source is checked for every variable)."""
        if Problem(key, text) not in self.errors:
            self.errors.append(Problem(key, text))

    def warn(self, key: str, text: str) -> None:
        if Problem(key, text) not in self.warnings:
            self.warnings.append(Problem(key, text))

    def line(self, p: Problem) -> str:
        return f"{self.source}: {p}"

    def raise_first(self) -> None:
        if self.errors:
            extra = f" (and {len(self.errors) - 1} more)" if len(self.errors) > 1 else ""
            raise DbcError(self.line(self.errors[0]) + extra)


class CheckerBase:
    """The report, the ids seen so far, and the look-ups every group of checks uses."""

    def __init__(self, config: GatewayConfig, db: Database) -> None:
        self.config = config
        self.db = db
        self.report = Report(config.source)
        self.names = [m.name for m in db.messages]
        self.files = ", ".join(p.name for p in config.dbc_files)
        self.objections = strict_objections(db) if not config.dbc_strict else {}
        self.inputs: dict[int, tuple[str, str]] = {}  # frame key -> (message, config key)
        self.outputs: dict[int, tuple[str, str]] = {}
        self._unprotected: set[str] = set()  # Reset sources already reported unprotected

    def message(
        self,
        key: str,
        name: str,
        output: bool = False,
        ours: bool = False,
        multiplexed: bool = False,
    ) -> Message | None:
        """The message, or an error; ``ours``: a message ``quadvote dbc`` can generate;
        ``multiplexed``: an output that may be (the E2E status frame's pages)."""
        msg = find_message(self.db, name)
        if msg is None:
            text = f"message {name!r} is not in {self.files}{suggest(name, self.names)}"
            if ours:
                text += (
                    f"; quadvote dbc -c {self.config.source} -o FILE.dbc writes it, then add "
                    f"FILE.dbc to dbc"
                )
            self.report.error(key, text)
            return None
        if msg.is_container:
            self.report.error(key, f"message {name!r} is a container message (not supported)")
            return None
        if output and msg.is_multiplexed() and not multiplexed:
            self.report.error(
                key, f"message {name!r} is multiplexed: quadvote sends plain messages only"
            )
            return None
        if output and msg.name in self.objections:
            self.report.error(
                key,
                f"message {name!r} is sent by quadvote, but {self.objections[msg.name]} "
                f"(only input messages may be loaded leniently)",
            )
            return None
        self.frame_length(key, msg)
        return msg

    def frame_length(self, key: str, msg: Message) -> None:
        fd = self.config.bus.fd
        if (msg.length > 8 or msg.is_fd) and not fd:
            self.report.error(
                key,
                f"message {msg.name} ({msg.length} bytes{', CAN FD' if msg.is_fd else ''}) "
                f"needs a CAN FD bus (bus.fd: true)",
            )
        elif fd and msg.length not in FD_LENGTHS:
            self.report.error(key, f"message {msg.name}: {msg.length} bytes is not a CAN FD length")

    def elsewhere(self, name: str, skip: Message) -> list[Message]:
        return [m for m in self.db.messages if m is not skip and find_signal(m, name)]

    def signal(self, key: str, msg: Message | None, name: str, hint: str = "") -> Signal | None:
        """The signal, or an error that says where it is when it is in another message;
        ``hint`` is what the config could write instead (``{other}``: that message)."""
        if msg is None:
            return None
        sig = find_signal(msg, name)
        if sig is None:
            names = [s.name for s in msg.signals]
            text = f"signal {name!r} is not in message {msg.name}"
            others = self.elsewhere(name, msg)
            if others:
                where = ", ".join(f"{m.name} ({format_id(m)})" for m in others)
                text += f"; it is in {where}"
                if hint:
                    text += f": {hint.format(other=others[0].name, name=name)}"
            else:
                text += suggest(name, names)
            self.report.error(key, text)
        return sig

    def note_input(self, msg: Message, key: str) -> None:
        self.inputs.setdefault(frame_key(msg.frame_id, msg.is_extended_frame), (msg.name, key))

    def frame_id(self, key: str, msg: Message, want: int | None) -> None:
        if want is None:
            return
        if frame_key(msg.frame_id, msg.is_extended_frame) != frame_key(want, want > 0x7FF):
            self.report.error(
                key,
                f"message {msg.name} is {format_id(msg)} in the DBC, not {format_frame_id(want)} "
                f"(regenerate it with quadvote dbc, or correct frame_id)",
            )

    def e2e(self, spec: E2EConfig, msg: Message) -> None:
        for key, text in e2e_profile(spec, msg)[1]:
            self.report.error(key, text)
