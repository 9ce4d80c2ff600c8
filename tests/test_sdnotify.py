"""gateway.daemon.sdnotify over a real AF_UNIX datagram socket (no mocks)."""

from __future__ import annotations

import os
import socket
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from gateway.daemon.sdnotify import SdNotify


@pytest.fixture
def listener(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(1.0)
    yield sock, path
    sock.close()


def recv_all(sock: socket.socket, wait: float = 0.05) -> list[str]:
    out = []
    sock.settimeout(wait)
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except TimeoutError:
        return out


def test_no_socket_is_a_noop() -> None:
    n = SdNotify(env={})
    assert not n.enabled and not n.watchdog_enabled
    assert n.ready() is False and n.watchdog() is False and n.stopping() is False


def test_ready_status_stopping(listener: tuple[socket.socket, str]) -> None:
    sock, path = listener
    n = SdNotify(env={"NOTIFY_SOCKET": path})
    assert n.enabled and not n.watchdog_enabled
    assert n.ready("bus open")
    assert sock.recv(4096) == b"READY=1\nSTATUS=bus open"
    assert n.status("cycles=5")
    assert sock.recv(4096) == b"STATUS=cycles=5"
    assert n.reloading()
    assert sock.recv(4096).startswith(b"RELOADING=1\nMONOTONIC_USEC=")
    assert n.stopping()
    assert sock.recv(4096) == b"STOPPING=1"
    n.close()


def test_abstract_namespace() -> None:
    name = f"quadvote-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(1.0)
    n = SdNotify(env={"NOTIFY_SOCKET": "@" + name})
    assert n.ready()
    assert sock.recv(4096) == b"READY=1"
    sock.close()


def test_watchdog_at_half_the_timeout(listener: tuple[socket.socket, str]) -> None:
    sock, path = listener
    n = SdNotify(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})
    assert n.watchdog_interval == pytest.approx(0.1)
    pings = 0
    end = time.monotonic() + 0.55
    while time.monotonic() < end:  # a loop calling it every millisecond
        pings += n.watchdog()
        time.sleep(0.001)
    assert 4 <= pings <= 7
    assert recv_all(sock) == ["WATCHDOG=1"] * pings


def test_watchdog_pid_of_another_process_disables(listener: tuple[socket.socket, str]) -> None:
    _, path = listener
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000", "WATCHDOG_PID": str(os.getpid() + 1)}
    assert not SdNotify(env=env).watchdog_enabled
    env["WATCHDOG_PID"] = str(os.getpid())
    assert SdNotify(env=env).watchdog_enabled


def test_vanished_socket_never_raises(tmp_path: Path) -> None:
    n = SdNotify(env={"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert n.ready() is False


def test_a_reader_that_is_behind_never_blocks_the_sender(
    listener: tuple[socket.socket, str],
) -> None:
    # found on the vcan bench: a notify socket nobody read stopped the loop after
    # its queue's 10 datagrams; the sends now fail at once instead
    sock, path = listener
    n = SdNotify(env={"NOTIFY_SOCKET": path})
    t0 = time.monotonic()
    sent = [n.status(f"cycle {i}") for i in range(200)]
    assert time.monotonic() - t0 < 5.0  # blocking would be forever: any bound will do
    assert sent[0] and not all(sent)
    assert recv_all(sock)[0] == "STATUS=cycle 0"
