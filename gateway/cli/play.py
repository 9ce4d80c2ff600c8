"""``quadvote play``: a log onto a live bus at its recorded pace, like canplayer.

Drift-free pacing on absolute deadlines; the interface may go down and come back
(canplayer exits on ENETDOWN; this keeps playing and counts the frames it could not
send). The sensor source for a vcan bench: ``quadvote simulate`` writes the log.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys

from gateway.cli.argtypes import positive, positive_seconds

HELP = "play a recorded log onto a CAN bus at its recorded pace (like canplayer)"


def _loops(text: str) -> float:
    if text in ("inf", "i"):
        return math.inf
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number or inf (got {text!r})") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1 (got {text!r})")
    return float(n)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", metavar="LOG", help="log file(s), played in time order")
    parser.add_argument("--interface", help="python-can interface, e.g. socketcan")
    parser.add_argument("--channel", help="bus channel, e.g. vcan0")
    parser.add_argument(
        "-c",
        "--config",
        metavar="CONFIG",
        help="play onto this gateway config's buses: each log channel onto its bus "
        "(bus[i].log_channel); --interface then replaces every bus's interface",
    )
    parser.add_argument("--loop", type=_loops, default=1.0, metavar="N|inf", help="repeat N times")
    parser.add_argument(
        "--speed", type=positive, default=1.0, metavar="X", help="X times the recorded pace"
    )
    parser.add_argument("--log-channel", metavar="C", help="play only this channel of the log")
    parser.add_argument(
        "--max-gap",
        type=positive_seconds,
        metavar="S",
        help="shorten pauses in the log to S seconds",
    )
    parser.add_argument("--fd", action="store_true", help="open the bus for CAN FD frames")


def run(args: argparse.Namespace) -> int:
    from gateway.canbus.bus import GatewayBus
    from gateway.canbus.busset import BusSet
    from gateway.cli.run import setup_logging
    from gateway.errors import InputError
    from gateway.files.config import BusConfig
    from gateway.files.logs import read_logs
    from gateway.tools.play import Pacer, Player, timeline

    buses = None
    if args.config is not None:
        from gateway.files.config import load_config
        from gateway.files.config.buses import log_channel_map

        if args.channel is not None:
            raise InputError("--channel: the config names the channels (leave it out with -c)")
        config = load_config(args.config).with_bus(args.interface)
        buses = log_channel_map(config.buses)
        targets = list(config.buses)
    elif args.interface is None or args.channel is None:
        raise InputError("--interface and --channel are required (or -c CONFIG)")
    else:
        targets = [BusConfig(args.interface, args.channel, fd=args.fd)]
    listener = setup_logging(getattr(args, "debug", False))
    try:
        # the files are checked before the bus
        first = read_logs(args.logs, channel=args.log_channel, buses=buses)
        opened_buses: list[GatewayBus] = []
        try:
            for target in targets:
                opened_buses.append(GatewayBus.open(target))
        except BaseException:
            for one in opened_buses:
                one.shutdown()
            raise
        bus = BusSet(opened_buses, [t.name for t in targets])
        player = Player(bus, Pacer(args.speed, max_gap=args.max_gap))
        opened = [first]

        def open_frames():
            if opened:
                return opened.pop()
            return read_logs(args.logs, channel=args.log_channel, buses=buses)

        signal.signal(signal.SIGTERM, lambda *_: player.request_stop())
        signal.signal(signal.SIGINT, lambda *_: player.request_stop())
        try:
            stats = player.play(timeline(open_frames, args.loop))
        finally:
            bus.shutdown()
    finally:
        listener.stop()  # every line logged is out before the summary
    for warning in first.warnings():
        print(f"warning: {warning}", file=sys.stderr)
    print(f"{bus.name}: {stats.line()}", file=sys.stderr)
    return 0
