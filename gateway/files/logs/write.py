"""Writing outputs that are never half-written: a temporary file, then a rename.

Every output quadvote writes to a file (the replay's log, CSVs, events, summary,
``quadvote vote -o``, ``quadvote simulate -o``) goes through :func:`atomic_output`:
it is written to a temporary file in the target's directory and renamed over the
target only when it is complete. An error (or Ctrl-C) on the way removes the
temporary file and leaves any existing target as it was. The new file gets the mode
of the file it replaces, or for a new file the mode a plain ``open`` would give it
(0666 less the umask), never ``mkstemp``'s 0600. A target that exists and is not a
regular file (``/dev/full``, a FIFO) is refused: the rename would replace the device.

No command may write over a file it reads: :func:`refuse_inputs` compares every
output path with every input by device and inode (after symlinks, so a symlink or a
hard link to the recording is the recording) before anything is written.

:class:`LogWriter` writes CAN frames as BLF, ASC or candump through python-can's
writers, byte-identical from run to run: the ASC ``date`` line is the first
frame's time, not the time of writing, and its milliseconds are zero-padded (python-
can writes 10 ms as ``.10``, which its own reader takes for 100 ms).
"""

from __future__ import annotations

import contextlib
import io
import os
import stat
import struct
import tempfile
from collections.abc import Iterable, Iterator
from datetime import datetime
from pathlib import Path
from typing import IO, Any

import can
from can.util import channel2int

from gateway.errors import InputError

#: output log formats (``--format``) and their suffix
WRITE_FORMATS = {"blf": ".blf", "asc": ".asc", "log": ".log"}


def _new_file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def check_target(path: str | Path) -> Path:
    """The target as a Path, refused at once when it cannot be a file (a directory, a
    device, a FIFO)."""
    target = Path(path)
    try:
        st = target.stat()
    except OSError:
        return target  # nothing there (or unreachable): atomic_output says why it fails
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{target}: is a directory, expected a file name")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(
            f"{target}: is not a regular file (a device, FIFO or socket): give a file name"
        )
    return target


def output_dir(path: str | Path) -> Path:
    """The output directory ``path``, created when missing; a one-line error when it
    cannot be (a file in the way, no permission)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"{out}: cannot create the output directory: {exc.strerror or exc}"
            + (f" ({exc.filename})" if exc.filename and str(exc.filename) != str(out) else "")
        ) from None
    return out


def _identity(path: str | Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def refuse_inputs(outputs: Iterable[str | Path], inputs: Iterable[str | Path | None]) -> None:
    """Raise :class:`InputError` when an output would be written over an input.

    Files are compared by device and inode, so ``-o .`` beside the recording, a
    symlink to it and a hard link of it are all caught; outputs that do not exist yet
    cannot be inputs. The error names both paths.
    """
    seen: dict[tuple[int, int], str] = {}
    for p in inputs:
        if p is None:
            continue
        key = _identity(p)
        if key is not None:
            seen.setdefault(key, str(p))
    for out in outputs:
        key = _identity(out)
        hit = None if key is None else seen.get(key)
        if hit is not None:
            same = "" if os.path.abspath(out) == os.path.abspath(hit) else " (the same file)"
            raise InputError(
                f"output {out} is the input {hit}{same}: it would be overwritten; nothing "
                "written (choose another output)"
            )


@contextlib.contextmanager
def atomic_output(path: str | Path, binary: bool = False) -> Iterator[IO[Any]]:
    """A file object for ``path``; renamed into place when the block ends without error."""
    target = check_target(path)
    parent = target.parent if str(target.parent) else Path(".")
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        mode = _new_file_mode()
    except OSError as exc:
        raise InputError(f"{target}: cannot write: {exc.strerror or exc}") from None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise InputError(f"{target}: cannot write: {exc.strerror or exc}") from None
    try:
        f = os.fdopen(fd, "w+b") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")
        with f:
            yield f
            f.flush()
            os.fchmod(f.fileno(), mode)
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"{target}: cannot write: {exc.strerror or exc}") from None
        raise


def write_text(path: str | Path, text: str) -> None:
    """All of ``text`` to ``path``, atomically."""
    with atomic_output(path) as f:
        f.write(text)


def _datable(t: float) -> bool:
    """Can log time ``t`` be written as a date (BLF and ASC headers hold one)?"""
    try:
        datetime.fromtimestamp(t)
        datetime.fromtimestamp(t + 86400)  # and the rest of a day of frames after it
    except (ValueError, OverflowError, OSError):
        return False
    return True


class _ASCWriter(can.ASCWriter):
    """python-can's ASC writer with a reproducible, correctly padded ``date`` line."""

    def __init__(self, file: Any, start: float, **kwargs: Any) -> None:
        self._start: datetime | None = datetime.fromtimestamp(start)
        super().__init__(file, **kwargs)
        self._start = None

    def _format_header_datetime(self, dt: datetime) -> str:
        if self._start is not None:  # the date line written by __init__
            dt = self._start
        msec = dt.microsecond // 1000
        return dt.strftime(self.FORMAT_DATE.format(f"{msec:03d}"))


class _CandumpWriter(can.CanutilsLogWriter):
    """python-can's candump writer, with error frames as the kernel gives them: their error
    class as the id (python-can writes every one as a bus error) and their data bytes
    (the controller's and the transceiver's details), on their own channel."""

    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_error_frame:
            super().on_message_received(msg)
            return
        if self.last_timestamp is None:
            self.last_timestamp = msg.timestamp or 0.0
        t = msg.timestamp
        timestamp = self.last_timestamp if t is None or t < self.last_timestamp else t
        channel = msg.channel if msg.channel is not None else self.channel
        if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
            channel = f"can{channel}"
        ident = (msg.arbitration_id & _CAN_ERR_MASK) or _CAN_ERR_BUSERROR
        data = bytes(msg.data or b"").hex().upper()
        self.file.write(f"({timestamp:f}) {channel} {_CAN_ERR_FLAG | ident:08X}#{data}\n")


_CAN_ERR_FLAG, _CAN_ERR_MASK, _CAN_ERR_BUSERROR = 0x20000000, 0x1FFFFFFF, 0x80

_FRAME48 = struct.Struct("<4sHHLLLHHQHBBL8s")  # base + v1 object header + CAN message


class _BLFWriter(can.BLFWriter):
    """python-can's BLF writer, with classic data and remote frames packed in one struct call.

    The same bytes as python-can's own path (a test compares them): a 16-byte base
    header, a 16-byte v1 header with nanosecond time, and the 16-byte CAN message
    object; CAN FD and error frames take python-can's path. It saves about half of the
    writer's time per frame, which is a fifth of a replay's.
    """

    _channels: dict[Any, int]

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_fd or msg.dlc > 8 or not _FAST_BLF:
            super().on_message_received(msg)
            return
        channels = self.__dict__.setdefault("_channels", {})
        channel = channels.get(msg.channel)
        if channel is None:
            number = channel2int(msg.channel)
            channel = self.channel if number is None else number + 1
            channels[msg.channel] = channel
        t = msg.timestamp
        if self.start_timestamp is None:
            self.start_timestamp = int(t * 1000) / 1000  # as python-can: ms, truncated
        self.stop_timestamp = t
        ns = int((t - self.start_timestamp) * 1e9)
        flags = (0x80 if msg.is_remote_frame else 0) | (0 if msg.is_rx else 1)
        ident = msg.arbitration_id | (0x80000000 if msg.is_extended_id else 0)
        self._buffer.append(
            _FRAME48.pack(
                b"LOBJ", 32, 1, 48, 1, 2, 0, 0, ns if ns > 0 else 0,
                channel, flags, msg.dlc, ident, bytes(msg.data),
            )
        )  # fmt: skip
        self._buffer_size += 48
        self.object_count += 1
        if self._buffer_size >= self.max_container_size:
            self._flush()


def _fast_blf_works() -> bool:
    """Whether the one-struct path gives python-can's bytes (checked once, at import)."""
    try:
        frames = [
            can.Message(timestamp=1.7e9 + k * 0.0101, arbitration_id=0x100 + k, data=[k, 2],
                        is_extended_id=k % 2 == 1, is_rx=k % 3 != 0, channel=k % 2)
            for k in range(6)
        ]  # fmt: skip
        frames.append(can.Message(timestamp=1.7e9 + 0.1, arbitration_id=5, is_remote_frame=True))
        out = []
        for cls in (can.BLFWriter, _BLFWriter):
            buf = io.BytesIO()
            w = cls(buf)
            for m in frames:
                w.on_message_received(m)
            w._flush()
            out.append(bytes(w._buffer[0]) if w._buffer else b"")
            out.append(buf.getvalue())
        return out[0] == out[2] and out[1] == out[3]
    except Exception:
        return False


class LogWriter:
    """CAN frames to a log file (``fmt`` blf, asc or log), renamed into place on close.

    Use it as a context manager; :meth:`write` takes a frame and its time (the frame's
    ``timestamp`` is set to it). An error inside the block leaves no file behind.
    """

    def __init__(self, path: str | Path, fmt: str, start: float = 0.0) -> None:
        if fmt not in WRITE_FORMATS:
            raise InputError(f"--format: must be one of {', '.join(WRITE_FORMATS)} (got {fmt!r})")
        self.path = check_target(path)
        if fmt != "log" and not _datable(start):
            raise InputError(
                f"{self.path}: {fmt.upper()} logs date their frames, and {start:.6g} s after "
                "1970 is no date (a corrupt time stamp?): write it with --format log"
            )
        self.fmt = fmt
        self.start = start
        self.frames = 0
        self._cm: Any = None
        self._writer: Any = None

    def __enter__(self) -> LogWriter:
        self._cm = atomic_output(self.path, binary=self.fmt == "blf")
        f = _KeepOpen(self._cm.__enter__())
        if self.fmt == "blf":
            self._writer = _BLFWriter(f)
        elif self.fmt == "asc":
            self._writer = _ASCWriter(f, self.start)
        else:
            self._writer = _CandumpWriter(f)
        return self

    def write(self, msg: can.Message, t: float) -> None:
        msg.timestamp = t
        self._writer.on_message_received(msg)
        self.frames += 1

    def __exit__(self, kind: Any, exc: Any, tb: Any) -> None:
        writer, self._writer = self._writer, None
        try:
            if writer is not None and kind is None:
                writer.stop()  # BLF: the last container and the header
        finally:
            self._cm.__exit__(kind, exc, tb)


class _KeepOpen:
    """The temporary file as python-can's writers see it: their ``stop()`` cannot close
    it (:func:`atomic_output` closes it once the rename is decided)."""

    def __init__(self, f: IO[Any]) -> None:
        self._f = f

    def close(self) -> None:
        self._f.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


_FAST_BLF = True
_FAST_BLF = _fast_blf_works()
