"""End-to-end protection of CAN frames: AUTOSAR E2E Profile 1 and 2 style, CRC8 + alive counter.

A CAN bus has no authentication and its own CRC ends at each controller: a
frame corrupted inside a node, a sender stuck repeating its last frame, or a
second node replaying an old one all arrive as well-formed frames. The E2E
header of each protected frame lets the receiver tell: a CRC8 over the frame
(and a Data ID that names the sender), and a 4-bit alive counter that moves by
one per frame.

Layout (AUTOSAR's): the CRC is the byte at ``offset`` (always 0 in profile 2),
the counter the low nibble of the next byte. The CRC covers the first
``length`` bytes of the frame (0: all) except the CRC byte itself.

- **Profile 1**: CRC-8 SAE J1850 (polynomial 0x1D) over the Data ID (16 bits,
  included as both bytes, the low byte only, alternating by counter parity, or
  the low byte with the high byte's low nibble sent in the frame; AUTOSAR's
  ``DataIDMode``) and the data. The counter runs 0..14; 15 is never sent.
- **Profile 2**: CRC-8H2F (polynomial 0x2F, AUTOSAR's second CRC-8) over the
  data and one byte of a 16-byte Data ID list chosen by the counter. The
  counter runs 0..15.

The CRC arithmetic is the PyPI package ``autosar-e2e`` (C, MIT; version pinned
in pyproject.toml), checked against published CRC check values and an
independent bit-wise model in tests/test_e2e.py; nothing here computes a CRC
by hand. The counter rules are this module's, the same for both profiles:

- the first frame after start (or after :meth:`E2EChecker.reset`) is accepted
  on its CRC alone: there is no counter yet to compare with;
- ``delta = (counter - previous) mod 15`` (profile 1) or ``mod 16`` (profile 2);
  0 is :attr:`Reason.REPEATED` (a stuck or replaying sender), more than
  ``max_delta_counter`` is :attr:`Reason.JUMP` (frames lost, or foreign ones);
- a frame refused for its CRC or its counter value leaves the previous counter
  as it was; a frame refused for a jump becomes the new reference, so that a
  sender that restarted costs one frame and not all of them.

E2E detects faults; it is no defence against a node that knows the Data ID
and means harm.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import e2e

#: Profile 1's ``DataIDMode`` names -> the library's constants
DATA_ID_MODES: dict[str, int] = {
    "both": e2e.p01.E2E_P01_DATAID_BOTH,
    "alt": e2e.p01.E2E_P01_DATAID_ALT,
    "low": e2e.p01.E2E_P01_DATAID_LOW,
    "nibble": e2e.p01.E2E_P01_DATAID_NIBBLE,
}
#: 0 is the alive counter alone (no CRC): for frames that carry a counter and nothing else
PROFILES = (0, 1, 2)


class Reason(enum.IntEnum):
    """Why a protected frame was refused (``OK``: it was not)."""

    OK = 0
    CRC = 1  # the CRC does not match: corrupted, or sent with another Data ID
    REPEATED = 2  # the counter did not move: a stuck or replaying sender
    JUMP = 3  # the counter moved by more than max_delta_counter
    BAD_COUNTER = 4  # profile 1 only: counter value 15, which profile 1 never sends

    @property
    def label(self) -> str:
        return self.name.lower()


#: reason names in code order, for counters in the status frame and the record
REASONS: tuple[str, ...] = tuple(r.label for r in Reason)


@dataclass(frozen=True)
class E2EProfile:
    """How one message is protected: profile, header position, Data ID, counter tolerance."""

    profile: int = 1
    offset: int = 0  # byte of the CRC; the counter is the low nibble of byte offset + 1
    length: int = 0  # bytes covered from the frame's start, the CRC byte excepted (0: all)
    data_id: int = 0  # profile 1: 16 bits
    data_id_mode: str = "both"  # profile 1: both, alt, low, nibble
    data_id_list: bytes = field(default=bytes(16))  # profile 2: 16 bytes
    max_delta_counter: int = 1  # largest accepted counter step (1: no frame may be lost)
    counter_bits: int = 4  # profile 0: the counter signal's width (profiles 1 and 2: 4)

    def problems(self, frame_length: int) -> list[str]:
        """What is wrong with this profile for frames of ``frame_length`` bytes (none: [])."""
        out = []
        if self.profile not in PROFILES:
            out.append(f"profile must be 0 (alive counter), 1 or 2 (got {self.profile!r})")
            return out
        if self.profile == 0:
            if not 2 <= self.counter_bits <= 8:
                out.append(f"the alive counter must have 2..8 bits (got {self.counter_bits})")
        elif not 0 <= self.offset <= frame_length - 2:
            out.append(
                f"the E2E header (CRC byte {self.offset}, counter byte {self.offset + 1}) "
                f"does not fit a {frame_length}-byte frame"
            )
        if self.profile and self.length and not self.offset + 2 <= self.length <= frame_length:
            out.append(
                f"length {self.length} must cover the header (at least {self.offset + 2}) "
                f"and fit the {frame_length}-byte frame"
            )
        if self.profile == 1:
            if not 0 <= self.data_id <= 0xFFFF:
                out.append(f"data_id must be 0..65535 for profile 1 (got {self.data_id!r})")
            if self.data_id_mode not in DATA_ID_MODES:
                out.append(
                    f"data_id_mode must be one of {', '.join(DATA_ID_MODES)} "
                    f"(got {self.data_id_mode!r})"
                )
            elif self.data_id_mode == "nibble" and self.data_id > 0x0FFF:
                out.append(f"data_id_mode nibble sends 12 bits of data_id (got {self.data_id:#x})")
        elif self.profile == 2:
            if self.offset != 0:
                out.append(f"profile 2 has its header at byte 0 (got offset {self.offset})")
            if len(self.data_id_list) != 16:
                out.append(f"data_id_list must be 16 bytes (got {len(self.data_id_list)})")
        if not 1 <= self.max_delta_counter < self.modulus:
            out.append(
                f"max_delta_counter must be 1..{self.modulus - 1} (got {self.max_delta_counter!r})"
            )
        return out

    @property
    def modulus(self) -> int:
        """The counter's period: 15 for profile 1 (0..14), 16 for profile 2, 2**bits for 0."""
        if self.profile == 1:
            return 15
        return 16 if self.profile == 2 else 2**self.counter_bits


def _check_crc(profile: E2EProfile, buf: bytearray) -> bool:
    if profile.profile == 1:
        return e2e.p01.e2e_p01_check(
            buf,
            profile.data_id,
            data_id_mode=DATA_ID_MODES[profile.data_id_mode],
            length=profile.length,
            offset=profile.offset,
        )
    return e2e.p02.e2e_p02_check(buf, profile.data_id_list, length=profile.length)


class E2EChecker:
    """The receiving side for one sender's frames of one message: CRC and counter.

    ``counts[reason]`` counts every frame checked, by :class:`Reason`.
    """

    def __init__(self, profile: E2EProfile, frame_length: int) -> None:
        bad = profile.problems(frame_length)
        if bad:
            raise ValueError("; ".join(bad))
        self.profile = profile
        self.frame_length = frame_length
        self.counter: int | None = None  # the previous accepted (or jumped-to) counter
        self.counts = [0] * len(Reason)
        self._buf = bytearray(frame_length)
        self._counter_byte = profile.offset + 1
        self._modulus = profile.modulus
        self._max_delta = profile.max_delta_counter

    def reset(self) -> None:
        """Forget the previous counter (the next frame is judged on its CRC alone)."""
        self.counter = None

    def check(self, data: bytes | bytearray) -> Reason:
        """Judge one received frame's payload (of the configured length) and count it."""
        reason = self._judge(data)
        self.counts[reason] += 1
        return reason

    def check_counter(self, counter: int) -> Reason:
        """Profile 0: judge a frame's decoded alive counter alone, and count it."""
        reason = Reason.BAD_COUNTER if not 0 <= counter < self._modulus else self._sequence(counter)
        self.counts[reason] += 1
        return reason

    def _judge(self, data: bytes | bytearray) -> Reason:
        buf = self._buf
        if len(data) != self.frame_length:
            raise ValueError(f"expected {self.frame_length} bytes, got {len(data)}")
        if self.profile.profile == 0:
            raise ValueError("profile 0 has no header to check: use check_counter()")
        buf[:] = data  # the library wants a writable buffer, even to check
        counter = buf[self._counter_byte] & 0x0F
        if counter >= self._modulus:  # before the CRC: the library refuses it as a bad CRC
            return Reason.BAD_COUNTER
        if not _check_crc(self.profile, buf):
            return Reason.CRC
        return self._sequence(counter)

    def _sequence(self, counter: int) -> Reason:
        previous = self.counter
        if previous is None:
            self.counter = counter
            return Reason.OK
        delta = (counter - previous) % self._modulus
        if delta == 0:
            return Reason.REPEATED
        self.counter = counter
        return Reason.JUMP if delta > self._max_delta else Reason.OK


class E2EProtector:
    """The sending side for one message: the next counter value and the CRC, in place."""

    def __init__(self, profile: E2EProfile, frame_length: int) -> None:
        bad = profile.problems(frame_length)
        if profile.profile == 0:
            bad.append("profile 0 (the alive counter alone) cannot protect a frame")
        if bad:
            raise ValueError("; ".join(bad))
        self.profile = profile
        self.frame_length = frame_length
        #: the counter of the previous frame sent; the first frame sent carries 0
        self.counter = profile.modulus - 1
        self._counter_byte = profile.offset + 1

    def protect(self, data: bytearray) -> None:
        """Write the next counter and the CRC into ``data`` (the frame's payload)."""
        if len(data) != self.frame_length:
            raise ValueError(f"expected {self.frame_length} bytes, got {len(data)}")
        p = self.profile
        i = self._counter_byte
        # the library increments the counter it finds in the frame: give it ours
        data[i] = (data[i] & 0xF0) | self.counter
        if p.profile == 1:
            e2e.p01.e2e_p01_protect(
                data,
                p.data_id,
                data_id_mode=DATA_ID_MODES[p.data_id_mode],
                length=p.length,
                offset=p.offset,
                increment_counter=True,
            )
        else:
            e2e.p02.e2e_p02_protect(data, p.data_id_list, length=p.length, increment_counter=True)
        self.counter = data[i] & 0x0F

    def protected(self, data: bytes | bytearray) -> bytes:
        """A protected copy of ``data``."""
        buf = bytearray(data)
        self.protect(buf)
        return bytes(buf)


# ----------------------------------------------------------------- the E2E status frame


@dataclass(frozen=True)
class PageField:
    """One signal of a page of the E2E status frame (``<VAR>_<lane>_<suffix>``)."""

    name: str  # a Reason label for a count, or "state"
    suffix: str
    start: int
    bits: int
    text: str
    choices: tuple[tuple[int, str], ...] = ()


#: the newest frame's verdict of a lane that never sent a protected frame
NOT_RECEIVED = 15

#: the E2E status frame: an 8-byte multiplexed message, one page per protected sensor,
#: page ``4 * variable + lane - 1`` (lane 1..4, variables in config order); the page
#: number in byte 0 (the multiplexer, ``<prefix>_E2EPage``), then these signals. Counts
#: are since start and saturate at their maximum (8191); the record keeps the exact ones.
E2E_PAGE_BITS = 8
E2E_PAGE_FIELDS: tuple[PageField, ...] = (
    PageField(
        "state",
        "E2EState",
        8,
        4,
        "E2E verdict of the sensor's newest frame.",
        (
            (0, "Ok"),
            (1, "Crc"),
            (2, "Repeated"),
            (3, "Jump"),
            (4, "BadCounter"),
            (NOT_RECEIVED, "NotReceived"),
        ),
    ),
    PageField("crc", "E2ECrc", 12, 13, "Frames refused for their CRC since start."),
    PageField(
        "repeated", "E2ERepeated", 25, 13, "Frames refused for a repeated counter since start."
    ),
    PageField("jump", "E2EJump", 38, 13, "Frames refused for a counter jump since start."),
    PageField(
        "bad_counter",
        "E2EBadCounter",
        51,
        13,
        "Frames refused for counter value 15 (profile 1) since start.",
    ),
)
#: variables an 8-bit page number can tell apart
E2E_MAX_VARIABLES = (1 << E2E_PAGE_BITS) // 4


def page_of(variable: int, lane: int) -> int:
    """The E2E status page of ``lane`` (0..3) of the ``variable``-th variable."""
    return 4 * variable + lane


def page_signal(variable: str, lane: int, field: PageField) -> str:
    """The name of ``field``'s signal on the page of ``lane`` (0..3) of ``variable``."""
    return f"{variable}_{lane + 1}_{field.suffix}"
