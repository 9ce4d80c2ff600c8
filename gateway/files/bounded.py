"""Reading the files the gateway is given, with bounded work whatever they are.

A config, a parameter file, a DBC or a CSV named on the command line may be
anything: ``/dev/zero`` (endless), a FIFO (an ``open`` that blocks until someone
writes), a directory, or a regular file of gigabytes. Each is refused here with a
one-line error naming the file, before any of it is read: only regular files are
read, and the files read whole (YAML, DBC) must be no larger than their limit.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import IO

from gateway.errors import QuadvoteError

#: the largest YAML file read (config, parameters, scenario, grid): configs are kilobytes
YAML_MAX_BYTES = 4 << 20
#: the largest table read whole (a scenario's CSV signal)
TABLE_MAX_BYTES = 256 << 20
#: the largest DBC file read: a whole aircraft's database is a few megabytes
DBC_MAX_BYTES = 64 << 20


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def open_regular(
    path: str | Path, error: type[QuadvoteError], what: str = "file", *, missing: bool = False
) -> IO[bytes]:
    """``path`` opened for reading in binary, or ``error``: missing (``missing``: said as
    "no such WHAT"), unreadable, or not a regular file (a FIFO is opened without
    blocking, then refused)."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError as exc:
        if missing:
            raise error(f"{p}: no such {what}") from None
        raise error(f"{p}: cannot read: {exc.strerror}") from None
    except IsADirectoryError:
        raise error(f"{p}: is a directory, expected a {what}") from None
    except OSError as exc:
        raise error(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = _kind(mode)
            shown = f"is {kind}" if kind.startswith("a ") else kind
            raise error(f"{p}: {shown}, expected a {what}")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _too_large(path: str | Path, size: int, limit: int, what: str) -> str:
    return f"{path}: too large for a {what} ({size:,} bytes, at most {limit:,})"


def check_regular(
    path: str | Path,
    error: type[QuadvoteError],
    what: str = "file",
    limit: int | None = None,
    *,
    missing: bool = False,
) -> None:
    """Refuse ``path`` as :func:`open_regular` would (and when larger than ``limit``
    bytes), without keeping it open: for files a library opens itself."""
    with open_regular(path, error, what, missing=missing) as f:
        size = os.fstat(f.fileno()).st_size
    if limit is not None and size > limit:
        raise error(_too_large(path, size, limit, what))


def read_bounded(
    path: str | Path, limit: int, error: type[QuadvoteError], what: str = "file"
) -> bytes:
    """All of the regular file ``path``, or ``error`` when it holds more than ``limit`` bytes."""
    with open_regular(path, error, what) as f:
        size = os.fstat(f.fileno()).st_size
        data = f.read(limit + 1) if size <= limit else b""
    if size > limit or len(data) > limit:
        raise error(_too_large(path, max(size, len(data)), limit, what))
    return data
