"""The systemd notify protocol, by hand (sd_notify(3)): a datagram to ``$NOTIFY_SOCKET``.

Why not a library: it is a few lines, and the watchdog must be pinged from the
real-time loop itself, so that a stalled loop stops pinging and systemd
restarts the service (WatchdogSec=). Without ``$NOTIFY_SOCKET`` (not under
systemd) every call is a no-op. A leading ``@`` in the address is the abstract
namespace (a NUL byte). ``$WATCHDOG_PID``, when set, must be our pid.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)


def _address(raw: str) -> str | bytes | None:
    if raw.startswith("@"):
        return b"\0" + raw[1:].encode()
    if raw.startswith("/"):
        return raw
    return None  # vsock:... and other transports are not ours


class SdNotify:
    """A notifier bound to the environment at construction."""

    def __init__(
        self,
        env: Mapping[str, str] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        env = os.environ if env is None else env
        self.clock = clock
        self.address = _address(env.get("NOTIFY_SOCKET", ""))
        self._sock: socket.socket | None = None
        if self.address is not None:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            except OSError as exc:
                log.warning("systemd notify: cannot create socket (%s); disabled", exc)
        self.watchdog_interval: float | None = None
        usec, pid = env.get("WATCHDOG_USEC", ""), env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            # ping at half of the timeout, as sd_watchdog_enabled(3) recommends
            self.watchdog_interval = int(usec) / 2e6
        self._next_ping = 0.0
        self.sent = 0  # datagrams sent (for tests and the status line)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    @property
    def watchdog_enabled(self) -> bool:
        return self._sock is not None and self.watchdog_interval is not None

    def notify(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` lines in one datagram; False if not sent (never raises).

        Never waits either: the loop thread sends these, and a datagram socket whose
        reader is behind (its queue holds 10 datagrams by default) would block the
        sender until it reads. A message that does not fit is dropped (EAGAIN).
        """
        if self._sock is None or self.address is None:
            return False
        payload = "\n".join(assignments).encode()
        try:
            self._sock.sendto(payload, socket.MSG_DONTWAIT, self.address)
        except OSError as exc:
            log.debug("systemd notify: send failed: %s", exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        lines = ["READY=1"] + ([f"STATUS={status}"] if status else [])
        return self.notify(*lines)

    def reloading(self) -> bool:
        usec = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
        return self.notify("RELOADING=1", f"MONOTONIC_USEC={usec}")

    def stopping(self, status: str | None = None) -> bool:
        lines = ["STOPPING=1"] + ([f"STATUS={status}"] if status else [])
        return self.notify(*lines)

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def watchdog(self, now: float | None = None) -> bool:
        """Ping the watchdog if half its timeout has passed since the last ping.

        Called by the loop every cycle: cheap when nothing is due. Because only
        the loop calls it, a loop that stops cycling stops pinging.
        """
        if self.watchdog_interval is None or self._sock is None:
            return False
        now = self.clock() if now is None else now
        if now < self._next_ping:
            return False
        self._next_ping = now + self.watchdog_interval
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
