"""The local Reset source: ``quadvote reset`` asks a running gateway through a Unix socket.

A maintenance engineer at the bench resets the voter from a shell, not from a
CAN tool, and the gateway must know who did. The daemon listens on a Unix
stream socket (:func:`socket_path`):

* under systemd, ``$RUNTIME_DIRECTORY/reset.sock`` (the unit's
  ``RuntimeDirectory=quadvote/%i``: ``/run/quadvote/bench/reset.sock``), and,
  for a config in the unit's ``/etc/quadvote``, the same path from a shell, so
  ``quadvote reset -c /etc/quadvote/bench.yaml`` finds ``quadvote@bench``;
* elsewhere beside the maintenance record (``bench.db`` -> ``bench.reset.sock``),
  or at ``reset_policy.local.socket``; with neither, there is no local source.

The socket is mode 0660: its user and group may connect, nobody else (the
unit's directory is 0750 as well). It is bound under a temporary name, given
its mode, then renamed into place, so it is never reachable with a wider mode.
A socket left by a gateway that died is replaced; one a running gateway still
answers on is refused at start.

Each connection carries one request and one answer, one JSON object per line::

    -> {"reset": ["AOA"]}                 (null: every variable it may reset)
    <- {"instance": "bench", "source": "local:uid=1000(alice),pid=4242", "t": 812.25,
        "decisions": [{"variable": "AOA", "applied": true, "reason": ""}]}
    <- {"instance": "bench", "error": "no variable 'AOS' (variables: AOA, ...)"}

Who asked is the kernel's word, ``SO_PEERCRED`` (pid, uid, gid of the process
that connected), not the client's: it becomes the Reset's source in the record
(``local:uid=1000(alice),pid=4242``).

Threads: a thread of its own accepts the connections, and each is served by a
thread of its own, at most :data:`MAX_CLIENTS` at once: one more is refused at
once with a line that says so (nothing reset). Served one at a time, twelve
clients that connected and sent nothing held the socket two seconds each, and
``quadvote reset`` behind them gave up after its 10 s ("no answer") while its
request, read later, was applied: a slow client must never delay another's
answer. A client that sends nothing is dropped after :data:`READ_TIMEOUT_S`.
Each request goes into a :class:`gateway.core.reset.ResetInbox`; the real-time
loop never touches the socket. The stepping core decides the request at its
next step with the same Reset gate as a bus Reset (rate limit, inhibit
conditions) and applies it in that step; the client's thread then writes the
answer. A request is applied and answered, or neither: one the loop has not
taken within :attr:`ResetServer.answer_within` seconds, or whose client hung up
before it was taken, is withdrawn (answered as not done, if anyone listens) and
never decided afterwards; :func:`ask` waits longer than the server can take to
answer.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import pwd
import select
import socket
import stat
import struct
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from gateway.core.reset import LocalAnswer, LocalRequest, Peer, ResetInbox
from gateway.errors import LocalResetError
from gateway.files.record import (
    UNIT_CONFIG_DIR,
    group_hint,
    instance_name,
    owner_text,
    record_path,
    user_text,
)

log = logging.getLogger("quadvote")

#: the socket's name in a runtime directory
SOCKET_NAME = "reset.sock"
#: the shipped unit's runtime directories: ``RuntimeDirectory=quadvote/%i``
UNIT_RUNTIME_DIR = Path("/run/quadvote")
#: user and group may connect (connecting needs write access), nobody else
SOCKET_MODE = 0o660
#: a client has this long to send its request
READ_TIMEOUT_S = 2.0
#: connections served at once; one more is refused with a line saying so
MAX_CLIENTS = 8
#: how often a client's thread looks whether its client hung up, while it waits
HANGUP_POLL_S = 0.05
#: the longest request line read
MAX_REQUEST = 4096
#: AF_UNIX addresses hold this many bytes of path (sun_path, less its NUL)
MAX_PATH_BYTES = 107

_PEERCRED = struct.Struct("3i")  # struct ucred: pid, uid, gid


def socket_path(config: Any, environ: Mapping[str, str] | None = None) -> Path | None:
    """Where the local Reset socket of ``config`` is (None: no local source).

    The one answer for the daemon and ``quadvote reset -c``: the configured
    ``reset_policy.local.socket``; else ``$RUNTIME_DIRECTORY/reset.sock`` (the
    first directory); else, for a config in the unit's ``/etc/quadvote``, the
    unit's ``/run/quadvote/<instance>/reset.sock``; else beside the record
    (``<record stem>.reset.sock``).
    """
    local = config.reset_policy.local
    if not local.enabled:
        return None
    if local.socket is not None:
        return Path(local.socket)
    env = os.environ if environ is None else environ
    runtime = env.get("RUNTIME_DIRECTORY", "").split(":")[0]
    if runtime:
        return Path(runtime) / SOCKET_NAME
    if Path(str(config.source)).resolve().parent == UNIT_CONFIG_DIR:
        return UNIT_RUNTIME_DIR / instance_name(config) / SOCKET_NAME
    record = record_path(config, environ)
    if record is not None:
        return record.with_name(f"{record.stem}.reset.sock")
    return None


def _check_length(path: Path) -> None:
    if len(os.fsencode(path)) > MAX_PATH_BYTES:
        raise LocalResetError(
            f"{path}: a Unix socket path may have at most {MAX_PATH_BYTES} bytes: "
            "set reset_policy.local.socket to a shorter one"
        )


def _peer(conn: socket.socket) -> Peer:
    pid, uid, gid = _PEERCRED.unpack(
        conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size)
    )
    try:
        user: str | None = pwd.getpwuid(uid).pw_name
    except KeyError:
        user = None
    return Peer(pid, uid, gid, user)


def parse_request(line: bytes) -> tuple[str, ...] | None:
    """The variables of one request line (None: all); ValueError says what is wrong."""
    try:
        doc = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise ValueError("the request is not a JSON object on one line") from None
    if not isinstance(doc, dict) or set(doc) != {"reset"}:
        raise ValueError('the request must be {"reset": [variable names] or null}')
    names = doc["reset"]
    if names is None:
        return None
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ValueError('"reset" must be a list of variable names, or null for all')
    return tuple(names)


def answer_document(instance: str, peer: Peer | None, answer: LocalAnswer) -> dict[str, Any]:
    """The JSON answer written to the client."""
    doc: dict[str, Any] = {"instance": instance}
    if peer is not None:
        doc["source"] = peer.source
    if answer.error:
        doc["error"] = answer.error
        return doc
    doc["t"] = answer.t
    doc["decisions"] = [
        {"variable": name, "applied": applied, "reason": reason}
        for name, applied, reason in answer.decisions
    ]
    return doc


class ResetServer:
    """The daemon's side: the socket at ``path`` and the thread that serves it.

    ``answer_within``: how long a request may wait for the loop's next step (a
    callable: the period may change with a reload).
    """

    def __init__(
        self,
        path: Path,
        inbox: ResetInbox,
        *,
        instance: str,
        answer_within: Callable[[], float] = lambda: 2.0,
    ) -> None:
        self.path = Path(path)
        self.inbox = inbox
        self.instance = instance
        self.answer_within = answer_within
        self.served = 0  # connections answered
        self.refused = 0  # connections refused: MAX_CLIENTS were being served
        self._clients: set[threading.Thread] = set()
        self._clients_lock = threading.Lock()
        self._listener: socket.socket | None = None
        self._inode: tuple[int, int] | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._thread: threading.Thread | None = None

    # -- set-up -------------------------------------------------------------------------
    def start(self) -> ResetServer:
        """Bind the socket (mode 0660) and start serving it."""
        try:
            self._bind()
        except BaseException:
            self._wake_r.close()
            self._wake_w.close()
            raise
        self._thread = threading.Thread(target=self._serve, name="quadvote-reset", daemon=True)
        self._thread.start()
        return self

    def _bind(self) -> None:
        path = self.path
        _check_length(path)
        self._refuse_a_live_socket()
        try:
            path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
        except OSError as exc:
            raise LocalResetError(
                f"{path}: cannot create the socket's directory: {exc.strerror} "
                f"(running as {user_text()})"
            ) from exc
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        _check_length(tmp)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        try:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            sock.bind(os.fsencode(tmp))
            os.chmod(tmp, SOCKET_MODE)  # before anyone can reach it under its name
            os.replace(tmp, path)
            sock.listen(8)
        except OSError as exc:
            sock.close()
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise LocalResetError(
                f"{path}: cannot listen for local Resets: {exc.strerror} (running as {user_text()})"
            ) from exc
        st = os.stat(path)
        self._inode = (st.st_dev, st.st_ino)
        self._listener = sock

    def _refuse_a_live_socket(self) -> None:
        """A gateway that still answers on ``path`` keeps it; a dead one's is replaced."""
        path = self.path
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(st.st_mode):
            raise LocalResetError(
                f"{path}: exists and is not a socket; remove it or choose another"
            )
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        probe.settimeout(1.0)
        try:
            probe.connect(os.fsencode(path))
        except OSError:
            return  # nobody listening: a socket left by a gateway that stopped
        finally:
            probe.close()
        raise LocalResetError(
            f"{path}: another running quadvote takes local Resets here; give each gateway "
            "its own (reset_policy.local.socket)"
        )

    # -- serving ------------------------------------------------------------------------
    def _serve(self) -> None:
        listener = self._listener
        assert listener is not None
        while True:
            ready, _, _ = select.select([listener, self._wake_r], [], [])
            if self._wake_r in ready:
                return
            try:
                conn, _ = listener.accept()
            except OSError:
                continue
            with self._clients_lock:
                busy = len(self._clients) >= MAX_CLIENTS
                if not busy:
                    thread = threading.Thread(
                        target=self._client, args=(conn,), name="quadvote-reset-client"
                    )
                    thread.daemon = True
                    self._clients.add(thread)
            if busy:
                self._refuse(conn)
            else:
                thread.start()

    def _client(self, conn: socket.socket) -> None:
        try:
            self._handle(conn)
        except Exception:  # a bug must not end the local source for good
            log.exception("local Reset: a request failed")
        finally:
            conn.close()
            with self._clients_lock:
                self._clients.discard(threading.current_thread())

    def _refuse(self, conn: socket.socket) -> None:
        """More than MAX_CLIENTS at once: said at once, before any request is read."""
        self.refused += 1
        text = (
            f"the gateway is serving {MAX_CLIENTS} other local Reset connections: "
            "nothing was reset; try again"
        )
        try:
            peer: Peer | None = _peer(conn)
        except OSError:
            peer = None
        if self.refused == 1 or self.refused % 100 == 0:
            who = peer.source if peer is not None else "a client"
            log.warning("local Reset from %s: refused: %s (%d so far)", who, text, self.refused)
        conn.settimeout(0.5)
        self._send(conn, answer_document(self.instance, peer, LocalAnswer(None, error=text)))
        conn.close()

    def _handle(self, conn: socket.socket) -> None:
        conn.settimeout(READ_TIMEOUT_S)
        peer = _peer(conn)
        try:
            line = _read_line(conn)
            variables = parse_request(line)
        except (OSError, ValueError) as exc:
            timeout = isinstance(exc, TimeoutError)
            text = f"no request within {READ_TIMEOUT_S:g} s" if timeout else str(exc)
            log.warning("local Reset from %s: refused: %s", peer.source, text)
            self._send(conn, answer_document(self.instance, peer, LocalAnswer(None, error=text)))
            return
        request = LocalRequest(variables, peer)
        self.inbox.put(request)
        wait = self.answer_within()
        deadline = time.monotonic() + wait
        while not request.answered.wait(HANGUP_POLL_S):
            gone = _hung_up(conn)
            if not gone and time.monotonic() < deadline:
                continue
            if request.withdraw():  # never decided now
                text = (
                    "the client hung up before the gateway stepped: nothing was reset"
                    if gone
                    else f"the gateway did not step within {wait:g} s: nothing was reset"
                )
                request.reply(LocalAnswer(None, error=text))
            break
        request.answered.wait(5.0)  # claimed: the step that decides it is under way
        answer = request.answer or LocalAnswer(None, error="no answer from the gateway")
        if answer.error:
            log.warning("local Reset from %s: %s", peer.source, answer.error)
        else:
            log.info(
                "local Reset from %s: %s",
                peer.source,
                "; ".join(
                    f"{n} applied" if ok else f"{n} refused ({why})"
                    for n, ok, why in answer.decisions
                ),
            )
        self._send(conn, answer_document(self.instance, peer, answer))
        self.served += 1

    @staticmethod
    def _send(conn: socket.socket, doc: dict[str, Any]) -> None:
        with contextlib.suppress(OSError):  # the client went away: its loss
            conn.sendall(json.dumps(doc).encode() + b"\n")

    # -- stop ---------------------------------------------------------------------------
    def close(self, reason: str = "the gateway is stopping: nothing was reset") -> None:
        """Stop serving: requests waiting are answered with ``reason``; the socket goes."""
        self.inbox.close(reason)
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        with self._clients_lock:
            clients = list(self._clients)
        for thread in clients:  # answered by the inbox's close, or reading: bounded
            thread.join(READ_TIMEOUT_S + 1.0)
        if self._listener is not None:
            self._listener.close()
            self._listener = None
            with contextlib.suppress(OSError):
                st = os.lstat(self.path)
                if (st.st_dev, st.st_ino) == self._inode:  # still ours: remove it
                    self.path.unlink()
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> ResetServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _hung_up(conn: socket.socket) -> bool:
    """Has the client closed the connection? POLLHUP: both directions shut (a client
    that only shut its sending side, as ``socat`` does, still waits for the answer)."""
    poller = select.poll()
    poller.register(conn, select.POLLHUP)
    try:
        return any(ev & (select.POLLHUP | select.POLLERR) for _, ev in poller.poll(0))
    except OSError:
        return True


def _read_line(conn: socket.socket) -> bytes:
    buf = b""
    while b"\n" not in buf:
        chunk = conn.recv(MAX_REQUEST)
        if not chunk:
            break
        buf += chunk
        if len(buf) > MAX_REQUEST:
            raise ValueError(f"the request is longer than {MAX_REQUEST} bytes")
    return buf.split(b"\n", 1)[0]


# ------------------------------------------------------------------------ the client


def ask(path: Path, variables: Sequence[str] | None, timeout: float = 10.0) -> dict[str, Any]:
    """Send one request to the gateway at ``path``; its answer (LocalResetError if none)."""
    path = Path(path)
    _check_length(path)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
    sock.settimeout(timeout)
    try:
        try:
            sock.connect(os.fsencode(path))
        except OSError as exc:
            raise _connect_error(path, exc) from None
        request = {"reset": None if variables is None else list(variables)}
        try:
            sock.sendall(json.dumps(request).encode() + b"\n")
            buf = b""
            while b"\n" not in buf:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                buf += chunk
        except TimeoutError:
            raise LocalResetError(
                f"{path}: no answer from the gateway within {timeout:g} s"
            ) from None
        except OSError as exc:
            raise LocalResetError(f"{path}: the gateway's socket failed: {exc.strerror}") from None
    finally:
        sock.close()
    try:
        doc = json.loads(buf.split(b"\n", 1)[0].decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise LocalResetError(f"{path}: the answer is not quadvote's ({buf[:60]!r})") from None
    if not isinstance(doc, dict) or not ("error" in doc or "decisions" in doc):
        raise LocalResetError(f"{path}: the answer is not quadvote's ({buf[:60]!r})")
    return doc


def _connect_error(path: Path, exc: OSError) -> LocalResetError:
    if exc.errno == errno.ENOENT:
        return LocalResetError(
            f"{path}: no such socket: is the gateway running, with reset_policy.local on?"
        )
    if exc.errno == errno.ECONNREFUSED:
        return LocalResetError(
            f"{path}: no gateway is listening (a socket left by one that stopped)"
        )
    if exc.errno in (errno.EACCES, errno.EPERM):
        try:
            st = os.stat(path)
        except OSError:
            return LocalResetError(f"{path}: {user_text()} cannot reach the socket's directory")
        hint = group_hint(st, stat.S_IWGRP)
        who = user_text()
        return LocalResetError(f"{path}: {who} may not use the socket ({owner_text(st)}){hint}")
    if exc.errno == errno.ENOTSOCK or not path.is_socket():
        return LocalResetError(f"{path}: not a socket")
    return LocalResetError(f"{path}: cannot reach the gateway: {exc.strerror}")
