"""A sensor node on two (or more) buses: every frame of a candump log, sent on each.

    python tests/bench/dualnode.py LOG IFACE [IFACE ...]

As an ECU with one CAN controller per bus transmits: the same frame, at the same
time, on every bus, so that the gateway sees each frame twice and must count it
once. A bus that is down (``ip link set vcan1 down``: ENETDOWN) loses its copies
and the others carry on; its socket is opened again for the next frame, so the
frames return with the link, in step with the other bus (a ``canplayer`` per bus
would exit on ENETDOWN, and one started again replays its log from the top,
out of step with the other bus's copies). The log is played in a loop, as
``canplayer -l i`` plays it: its last line (a mark frame one period after the
last cycle) is the loop's length. Only the standard library: a start in the
bench's emulated guest costs no import of python-can.
"""

from __future__ import annotations

import errno
import signal
import socket
import struct
import sys
import time

#: struct can_frame: id, length, 3 bytes of padding, 8 bytes of data (linux/can.h)
FRAME = struct.Struct("=IB3x8s")
CAN_EFF_FLAG = 0x80000000


def read_log(path: str) -> list[tuple[float, int, bytes]]:
    """The log's frames: (time from its start, can_id with the EFF flag, data)."""
    out = []
    for line in open(path):  # noqa: SIM115 (read once, at start)
        parts = line.split()
        if len(parts) != 3 or not parts[0].startswith("("):
            continue
        ident, _, data = parts[2].partition("#")
        can_id = int(ident, 16) | (CAN_EFF_FLAG if len(ident) == 8 else 0)
        out.append((float(parts[0][1:-1]), can_id, bytes.fromhex(data)))
    return out


class Port:
    """One bus: a raw CAN socket, opened again after the link went away."""

    def __init__(self, iface: str) -> None:
        self.iface = iface
        self.sock: socket.socket | None = None
        self.sent = self.lost = 0

    def send(self, can_id: int, data: bytes) -> None:
        frame = FRAME.pack(can_id, len(data), data.ljust(8, b"\0"))
        try:
            if self.sock is None:
                self.sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
                self.sock.bind((self.iface,))
            self.sock.send(frame, socket.MSG_DONTWAIT)
            self.sent += 1
        except OSError as exc:
            self.lost += 1
            if exc.errno not in (errno.EAGAIN, errno.ENOBUFS) and self.sock is not None:
                self.sock.close()  # down or gone: a new socket for the next frame
                self.sock = None


def main(argv: list[str]) -> int:
    frames = read_log(argv[0])
    ports = [Port(i) for i in argv[1:]]
    length = frames[-1][0] or 1.0  # as canplayer -l i: the next loop at the last line's time
    stop = [False]
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__(0, True))
    t0 = time.monotonic()
    loop = 0
    while not stop[0]:
        base = t0 + loop * length
        for t, can_id, data in frames:
            wait = base + t - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if stop[0]:
                break
            for p in ports:
                p.send(can_id, data)
        loop += 1
    print(" ".join(f"{p.iface}: {p.sent} sent, {p.lost} lost" for p in ports), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
