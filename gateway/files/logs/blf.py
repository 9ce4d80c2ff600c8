"""A BLF reader that says what python-can's BLF reader does not.

python-can's :class:`can.BLFReader` returns CAN, CAN FD and extended error frames
and silently skips every other object: CAN error frames (object type 2, what
CANoe writes for an ASC ``ErrorFrame``), overload frames (type 3), driver errors,
markers, text. It also ends without a word when the file was cut in the middle of
an object, and a zero-size object makes it yield the same frame forever.

:class:`AuditedBLFReader` keeps python-can's frame decoding (its ``_parse_data``)
and replaces the container loop around it, so that it knows, per file:

* the objects inside the containers, by type, and which of them python-can
  returned: a container is scanned for its object signatures at C speed
  (``bytes.count``) and walked object by object only when that count differs from
  the frames returned (markers or error objects are in it);
* whether the file stopped early: a short container, a partial object left at the
  end, a header that announces more bytes or more objects than were found;
* corruption: a bad signature or size, a container that does not decompress, a
  frame count that cannot fit the container (the zero-size loop).

Corruption raises :class:`~gateway.errors.InputError` naming the file and the byte
offset; a truncation is reported in :attr:`truncated` and the frames before it are
returned (a log cut by a power loss is still worth replaying; the summary says so).
"""

from __future__ import annotations

import os
import struct
import zlib
from collections import Counter
from collections.abc import Iterator
from typing import Any

import can
from can.io import blf as _blf

from gateway.errors import InputError

#: BLF object types by number, for messages (the subset worth naming)
OBJECT_NAMES = {
    1: "CAN message",
    2: "CAN error frame",
    3: "CAN overload frame",
    4: "CAN statistics",
    5: "application trigger",
    31: "CAN driver error",
    65: "application text",
    73: "CAN extended error frame",
    74: "CAN driver extended error",
    86: "CAN message",
    96: "global marker",
    100: "CAN FD message",
    101: "CAN FD message",
    104: "CAN FD error frame",
    105: "CAN FD error frame",
    115: "restore point container",
}
#: object types python-can's reader turns into frames
RETURNED = frozenset({1, 73, 86, 100, 101})
#: bus events python-can's reader drops: error, overload and driver error frames (the
#: others it skips, markers, text, statistics, restore points, carry no bus traffic)
BUS_EVENTS = frozenset({2, 3, 31, 74, 104, 105})

_BASE = _blf.OBJ_HEADER_BASE_STRUCT
_CONTAINER = _blf.LOG_CONTAINER_STRUCT
_SIG = b"LOBJ"
#: the smallest object python-can can turn into a frame: base + v1 header + CAN message
_MIN_FRAME_OBJECT = _BASE.size + _blf.OBJ_HEADER_V1_STRUCT.size + _blf.CAN_MSG_STRUCT.size


def supported() -> bool:
    """Whether python-can's BLF reader has the internals this reader builds on."""
    return all(
        hasattr(_blf, n) for n in ("OBJ_HEADER_BASE_STRUCT", "LOG_CONTAINER_STRUCT")
    ) and hasattr(_blf.BLFReader, "_parse_data")


class AuditedBLFReader(_blf.BLFReader):
    """python-can's BLF frames, plus counts of what it skips and where a file stopped."""

    def __init__(self, file: Any, name: str, size: int | None = None) -> None:
        try:
            super().__init__(file)
        except (struct.error, _blf.BLFParseError) as exc:
            raise InputError(f"{name}: not a BLF file (no LOGG header: {exc})") from None
        self.name = name
        self.size = size  # bytes on disk (None: compressed or a stream)
        self.objects: Counter[int] = Counter()  # inner objects by type
        self.frames = 0  # frames python-can returned
        self.truncated: str | None = None
        self.notes: list[str] = []

    # -- the container loop ---------------------------------------------------------
    def __iter__(self) -> Iterator[can.Message]:  # type: ignore[override]
        f = self.file
        offset = f.tell()
        try:
            while True:
                head = f.read(_BASE.size)
                if not head:
                    break
                if len(head) < _BASE.size:
                    self.truncated = f"byte {offset}: the file ends inside an object header"
                    break
                signature, _, _, size, kind = _BASE.unpack(head)
                if signature != _SIG:
                    raise InputError(
                        f"{self.name}: byte {offset}: corrupt BLF: no object signature "
                        f"(found {signature!r})"
                    )
                if size < _BASE.size + (_CONTAINER.size if kind == _blf.LOG_CONTAINER else 0):
                    raise InputError(
                        f"{self.name}: byte {offset}: corrupt BLF: object of {size} bytes"
                    )
                body = f.read(size - _BASE.size)
                short = len(body) < size - _BASE.size
                f.read(size % 4)  # padding
                if kind != _blf.LOG_CONTAINER:
                    self.objects[kind] += 1  # a top-level object python-can ignores
                    offset += size + size % 4
                    if short:
                        self.truncated = f"byte {offset}: the file ends inside an object"
                        break
                    continue
                method, usize = _CONTAINER.unpack_from(body)
                payload = body[_CONTAINER.size :]
                if method == _blf.NO_COMPRESSION:
                    data = bytes(payload)
                elif method == _blf.ZLIB_DEFLATE:
                    try:
                        z = zlib.decompressobj()
                        data = z.decompress(payload)
                    except zlib.error as exc:
                        raise InputError(
                            f"{self.name}: byte {offset}: corrupt BLF container ({exc})"
                        ) from None
                    if not short and not z.eof:
                        short = True  # the deflate stream itself is cut
                else:
                    raise InputError(
                        f"{self.name}: byte {offset}: BLF container with unknown "
                        f"compression method {method}"
                    )
                yield from self._container(data, offset)
                if short:
                    self.truncated = (
                        f"byte {offset}: the file ends inside a container "
                        f"({len(data)} of {usize} bytes)"
                    )
                    break
                offset += size + size % 4
        finally:
            self._finish()
            self.stop()

    def _container(self, data: bytes, offset: int) -> Iterator[can.Message]:
        if self._tail:
            data = self._tail + data
        limit = len(data) // _MIN_FRAME_OBJECT + 1
        n = 0
        try:
            for msg in self._parse_data(data):
                n += 1
                if n > limit:
                    raise InputError(
                        f"{self.name}: container at byte {offset}: corrupt BLF: more frames "
                        f"than the container can hold (an object of size 0?)"
                    )
                yield msg
        except struct.error:
            pass  # an object continues in the next container
        except _blf.BLFParseError as exc:
            raise InputError(
                f"{self.name}: container at byte {offset}: corrupt BLF ({exc or 'bad object'})"
            ) from None
        end = self._pos
        self._tail = data[end:]
        self.frames += n
        if data.count(_SIG, 0, end) == n:
            self.objects[1] += n  # every object was a frame (the type does not matter here)
        else:
            self._classify(data, end, n)

    def _classify(self, data: bytes, end: int, returned: int) -> None:
        """Count the objects of one container by type (only when some were skipped)."""
        pos = 0
        kinds: Counter[int] = Counter()
        while pos < end:
            found = data.find(_SIG, pos, pos + 8)
            if found < 0:
                break
            _, _, _, size, kind = _BASE.unpack_from(data, found)
            kinds[kind] += 1
            if size <= 0:
                break
            pos = found + size
        frames = sum(v for k, v in kinds.items() if k in RETURNED)
        if frames != returned:  # a payload that happens to hold "LOBJ": trust the frames
            kinds[1] += returned - frames
        self.objects.update(kinds)

    # -- what the file header says ----------------------------------------------------
    def _finish(self) -> None:
        if self._tail and self.truncated is None:
            self.truncated = f"the last {len(self._tail)} bytes are an incomplete object"
        counted = sum(self.objects.values())
        if self.object_count and self.object_count > counted and self.truncated is None:
            self.truncated = (
                f"the header announces {self.object_count} objects, the file holds {counted}"
            )
        if self.size is not None and self.file_size:
            if self.file_size > self.size and self.truncated is None:
                self.truncated = (
                    f"the header announces {self.file_size} bytes, the file has {self.size}"
                )
            elif self.file_size < self.size and self.file_size <= _blf.FILE_HEADER_SIZE:
                self.notes.append(
                    "the header was never updated (the writer was not closed); "
                    "read to the end of the file"
                )

    def skipped(self, bus_events: bool = True) -> dict[str, int]:
        """Objects python-can's reader does not return, by name: the bus events among
        them (``bus_events``), or the others."""
        out: Counter[str] = Counter()
        for kind, n in self.objects.items():
            if kind in RETURNED or kind == _blf.LOG_CONTAINER:
                continue
            if (kind in BUS_EVENTS) == bus_events:
                out[OBJECT_NAMES.get(kind, f"object type {kind}")] += n
        return dict(out)


def file_size(path: str) -> int | None:
    try:
        return os.path.getsize(path)
    except OSError:
        return None
