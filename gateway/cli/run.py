"""``quadvote run``: the gateway daemon (under systemd: quadvote@.service).

Order of start-up, and why: config and DBC are checked first (a bad file is an
``error: ...`` before anything touches the bus); then the maintenance record is
opened (its writer thread starts before the real-time settings, so it never
runs at the loop's priority), and the local Reset socket (``quadvote reset``;
its thread too); then the real-time settings (before the bus, so
that mlockall covers its buffers); then the bus (a missing interface is a
one-line error naming the vcan commands); READY=1 only once the bus is open.
SIGHUP re-reads the same file with the same command-line overrides (one during
start-up is held, and applied once the loop runs);
SIGTERM/SIGINT stop after the current cycle and log the stop summary.

Log records go through a queue to a listener thread that writes stderr: the
loop thread formats a message and puts it on the queue, nothing more.
"""

from __future__ import annotations

import argparse
import logging
import logging.handlers
import os
import queue
import signal
import sys

from gateway.cli.argtypes import positive_seconds

HELP = "run the gateway: vote the configured sensors on the CAN bus until stopped"

#: journald reads a "<N>" syslog priority at the start of each line (SyslogLevelPrefix)
_PRIORITY = {
    logging.DEBUG: 7,
    logging.INFO: 6,
    logging.WARNING: 4,
    logging.ERROR: 3,
    logging.CRITICAL: 2,
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-c", "--config", required=True, metavar="CONFIG", help="gateway YAML")
    parser.add_argument("--interface", help="python-can interface (overrides bus.interface)")
    parser.add_argument("--channel", help="channel, e.g. vcan0 (overrides bus.channel)")
    parser.add_argument(
        "--mode", choices=("timer", "frame"), help="vote on the timer or on fresh frames"
    )
    parser.add_argument(
        "--duration",
        type=positive_seconds,
        metavar="S",
        help="stop after S seconds (default: never)",
    )


class _JournalFormatter(logging.Formatter):
    """No timestamps (journald adds its own), the level as a syslog priority prefix."""

    def format(self, record: logging.LogRecord) -> str:
        prio = _PRIORITY.get(record.levelno, 6)
        return f"<{prio}>{super().format(record)}"


def setup_logging(debug: bool = False) -> logging.handlers.QueueListener:
    """Log to stderr through a queue (journald-friendly under systemd, $JOURNAL_STREAM,
    timestamped otherwise); stop the returned listener to flush it."""
    handler = logging.StreamHandler(sys.stderr)
    if os.environ.get("JOURNAL_STREAM"):
        handler.setFormatter(_JournalFormatter("%(name)s: %(message)s"))
    else:
        handler.setFormatter(
            logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S")
        )
    return queued_logging(handler, logging.DEBUG if debug else logging.INFO)


def queued_logging(
    handler: logging.Handler, level: int = logging.INFO
) -> logging.handlers.QueueListener:
    """Make ``handler`` the root logger's only output, behind a queue and a thread."""
    records: queue.SimpleQueue[logging.LogRecord] = queue.SimpleQueue()
    listener = logging.handlers.QueueListener(records, handler)
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(records)]
    root.setLevel(level)
    logging.getLogger("can").setLevel(logging.WARNING)  # python-can is chatty at INFO
    # python-can imports asammdf when the mf4 extra is installed, and asammdf's numexpr
    # logs its thread count at INFO on import
    logging.getLogger("numexpr").setLevel(logging.WARNING)
    listener.start()
    return listener


def hold_sighup() -> list[int]:
    """SIGHUP's default action ends the process (exit 129, nothing logged): from here
    until the loop runs a SIGHUP is held instead, and applied once it runs."""
    held: list[int] = []
    signal.signal(signal.SIGHUP, lambda signum, _frame: held.append(signum))
    return held


def run(args: argparse.Namespace) -> int:
    held = hold_sighup()  # first: a SIGHUP during start-up must not end the daemon
    listener = setup_logging(getattr(args, "debug", False))
    try:
        return _run(args, held)
    finally:
        listener.stop()  # every line logged is out before main() prints an error


def _run(args: argparse.Namespace, held: list[int]) -> int:
    from gateway.core.reset import ResetInbox
    from gateway.daemon import builder, reload, rt
    from gateway.daemon.loop import Loop
    from gateway.daemon.sdnotify import SdNotify

    log = logging.getLogger("quadvote")
    overrides = {"interface": args.interface, "channel": args.channel, "mode": args.mode}
    warned: set[str] = set()  # each config warning once, not again on every reload
    gw = builder.load(args.config, warned=warned, **overrides)
    config, settings = gw.config, gw.settings
    record = gw.open_record()
    path = gw.record_path
    inbox = ResetInbox()
    try:
        server = gw.open_reset_server(inbox)
    except BaseException:
        if record is not None:
            record.close()
        raise
    # the fork server SIGHUP reloads are made by: started before the real-time settings,
    # so that it and its children run at normal priority without the locked memory
    reload.prepare()
    rt.apply(
        config.realtime.priority,
        config.realtime.lock_memory,
        config.realtime.cpus,
        config.realtime.cpu_dma_latency_us,
    )
    try:
        bus = gw.open_buses()
    except BaseException:
        if server is not None:
            server.close()
        if record is not None:
            record.log("error", f"cannot start: bus {config.bus.interface}:{config.bus.channel}")
            record.close()
        raise
    notifier = SdNotify()
    loop = Loop.of(
        gw,
        bus,
        record=record,
        notifier=notifier,
        reloader=reload.Reloader(
            args.config,
            warned=warned,
            timeout_s=config.reload.timeout_s,
            memory_mb=config.reload.memory_mb,
            **overrides,
        ),
        resets=inbox,
    )
    loop.install_signal_handlers()
    if held:
        log.info("SIGHUP during start-up: reloading %s once the loop runs", args.config)
        loop.request_reload()
    log.info(
        "running %s on %s, %g Hz, %s mode, %d variables%s%s",
        args.config,
        bus.name,
        settings.rate_hz,
        settings.mode,
        len(gw.pipeline.names),
        f", record {path}" if path else "",
        f", local Reset on {server.path}" if server is not None else ", no local Reset",
    )
    notifier.ready(f"bus {bus.name} open")
    try:
        loop.run(args.duration)
    finally:
        summary = loop.summary_text()
        notifier.stopping(loop.status_text())
        if server is not None:
            server.close()
        bus.shutdown()
        if record is not None:
            record.close()
        notifier.close()
    log.info("stopped: %s", summary)
    return 0
