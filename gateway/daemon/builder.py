"""A gateway built from its config in one place: ``run``, ``demo``, replay, the tests, the bench.

The chain is always the same: read and validate the config, load its DBC and
check the config against it (warnings are logged, errors raised), build the
pipeline and the stepping settings. What is opened from it (the bus, the
maintenance record) is opened here too, so every user opens them the same way.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from cantools.database.can import Database

from gateway.canbus.bus import GatewayBus
from gateway.canbus.busset import BusSet
from gateway.canbus.check import load_checked
from gateway.canbus.clock import MONOTONIC, Clock
from gateway.core.pipeline import Pipeline
from gateway.core.reset import ResetInbox
from gateway.core.stepper import LoopSettings, Stepper
from gateway.daemon.record_writer import RecordWriter
from gateway.files.config import GatewayConfig, load_config
from gateway.files.record import Record, instance_name, record_path

if TYPE_CHECKING:
    from gateway.daemon.reset_socket import ResetServer

log = logging.getLogger("quadvote")


@dataclass
class Gateway:
    """A checked config, its DBC, a pipeline and the settings it steps with."""

    config: GatewayConfig
    db: Database
    settings: LoopSettings
    pipeline: Pipeline

    @property
    def source(self) -> str:
        return self.config.source

    @property
    def record_path(self) -> Path | None:
        """Where the record goes (:func:`gateway.files.record.record_path`: the daemon's and
        ``quadvote faults``' one answer)."""
        return record_path(self.config)

    def stepper(self, origin: float = 0.0) -> Stepper:
        """The stepping core on this pipeline, its slot grid starting at ``origin``."""
        return Stepper(self.pipeline, self.settings, origin)

    def open_bus(self, clock: Clock = MONOTONIC) -> GatewayBus:
        """The config's (first) bus, filtered to the pipeline's input ids (BusError if
        missing); :meth:`open_buses` opens every bus of a config with redundant ones."""
        bus = self.config.bus
        return GatewayBus.open(bus, self.pipeline.can_filters(bus.name), clock=clock)

    def open_buses(self, clock: Clock = MONOTONIC) -> BusSet:
        """Every bus of the config as one :class:`BusSet` (one bus: that bus alone), each
        filtered to the ids accepted from it; BusError if one is missing (none left open)."""
        if len(self.config.buses) == 1:
            return BusSet([self.open_bus(clock)])
        opened: list[GatewayBus] = []
        try:
            for b in self.config.buses:
                opened.append(GatewayBus.open(b, self.pipeline.can_filters(b.name), clock=clock))
        except BaseException:
            for one in opened:
                one.shutdown()
            raise
        return BusSet(opened, self.config.bus_names)

    def open_record(self, clock: Clock = MONOTONIC) -> RecordWriter | None:
        """The maintenance record's writer (rows stamped with the config's instance name,
        times on ``clock``, the loop's), or None when the config keeps no record."""
        path = self.record_path
        if path is None:
            return None
        instance = instance_name(self.config)
        return RecordWriter(path, opener=lambda: Record(path, instance=instance, clock=clock.now))

    @property
    def reset_socket_path(self) -> Path | None:
        """Where ``quadvote reset`` reaches this gateway, None: no local Reset source.

        (:func:`gateway.daemon.reset_socket.socket_path`: the daemon's and the command's
        one answer)
        """
        from gateway.daemon.reset_socket import socket_path

        return socket_path(self.config)

    def open_reset_server(
        self, inbox: ResetInbox, answer_within: Callable[[], float] | None = None
    ) -> ResetServer | None:
        """The local Reset socket, served by a thread of its own that hands requests to
        ``inbox`` (give the same inbox to :meth:`loop`), or None without a local source.
        ``answer_within``: how long a request may wait for a step (default: 2 s, or
        three periods when longer)."""
        from gateway.daemon.reset_socket import ResetServer

        path = self.reset_socket_path
        if path is None:
            return None
        if answer_within is None:
            period = self.settings.period_s
            answer_within = lambda: max(2.0, 3 * period)  # noqa: E731
        server = ResetServer(
            path, inbox, instance=instance_name(self.config), answer_within=answer_within
        )
        return server.start()


def build(
    config: GatewayConfig, *, mode: str | None = None, warned: set[str] | None = None
) -> Gateway:
    """Check ``config`` against its DBC and build its pipeline (``mode`` overrides).

    Its warnings are logged, each once: ``warned`` holds those already logged, so
    that a reload logs only the new ones, not the same list on every SIGHUP.
    """
    db, report = load_checked(config)
    for warning in report.warnings:
        line = report.line(warning)
        if warned is None or line not in warned:
            log.warning("%s", line)
        if warned is not None:
            warned.add(line)
    return Gateway(config, db, LoopSettings.from_config(config, mode), Pipeline(config, db))


def load(
    path: str | Path,
    *,
    interface: str | None = None,
    channel: str | int | None = None,
    mode: str | None = None,
    warned: set[str] | None = None,
) -> Gateway:
    """Read the config file, apply the command-line overrides and :func:`build` it."""
    return build(load_config(path).with_bus(interface, channel), mode=mode, warned=warned)


def reloader(
    path: str | Path,
    running: GatewayConfig,
    *,
    interface: str | None = None,
    channel: str | int | None = None,
    mode: str | None = None,
    warned: set[str] | None = None,
) -> Callable[[], Gateway]:
    """What SIGHUP calls (in a helper thread): the same file with the same overrides.

    The bus stays open across a reload, so a changed ``bus`` section is said, and
    takes effect at the next restart.
    """

    def reload() -> Gateway:
        new = load(path, interface=interface, channel=channel, mode=mode, warned=warned)
        if new.config.buses != running.buses:
            log.warning("reload: bus settings changed; they take effect at the next restart")
        return new

    return reload
