"""The E2E codec (gateway/canbus/e2e.py) against the autosar-e2e library as an independent client.

Three layers of evidence: the library's CRC routines give the published check
values of the AUTOSAR CRC routines; a bit-wise model of the two profiles,
written here from their definitions, agrees with the library on random frames;
and the gateway's protector and checker agree with the library used directly.
"""

from __future__ import annotations

import e2e
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.canbus.e2e import DATA_ID_MODES, REASONS, E2EChecker, E2EProfile, E2EProtector, Reason

# -- the independent model -------------------------------------------------------------


def crc8(data: bytes, poly: int, init: int, xorout: int) -> int:
    """A bit-at-a-time CRC-8 (MSB first, no reflection)."""
    c = init
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c ^ xorout


def sae_j1850(data: bytes) -> int:
    return crc8(data, 0x1D, 0xFF, 0xFF)


def h2f(data: bytes) -> int:
    return crc8(data, 0x2F, 0xFF, 0xFF)


def model_p01(data: bytes, data_id: int, mode: str, offset: int = 0, length: int = 0) -> int:
    """Profile 1's CRC: SAE J1850 polynomial, start 0x00, no final XOR, over the Data ID
    bytes the mode includes and then the covered bytes but the CRC byte."""
    lo, hi = data_id & 0xFF, data_id >> 8
    counter = data[offset + 1] & 0x0F
    head = {
        "both": bytes([lo, hi]),
        "low": bytes([lo]),
        "alt": bytes([lo if counter % 2 == 0 else hi]),
        "nibble": bytes([lo, 0]),
    }[mode]
    end = length or len(data)
    return crc8(head + data[:offset] + data[offset + 1 : end], 0x1D, 0x00, 0x00)


def model_p02(data: bytes, data_id_list: bytes, length: int = 0) -> int:
    """Profile 2's CRC: CRC-8H2F over the covered bytes after the CRC byte, then the Data ID
    list's byte chosen by the counter."""
    end = length or len(data)
    counter = data[1] & 0x0F
    return h2f(data[1:end] + bytes([data_id_list[counter]]))


# -- published check values ------------------------------------------------------------

#: the AUTOSAR CRC routines' check values: input -> (CRC-8 SAE J1850, CRC-8H2F)
CRC_VECTORS = {
    "00000000": (0x59, 0x12),
    "f20183": (0x37, 0xC2),
    "0faa0055": (0x79, 0xC6),
    "00ff5511": (0xB8, 0x77),
    "332255aabbccddeeff": (0xCB, 0x11),
    "926b55": (0x8C, 0x33),
    "ffffffff": (0x74, 0x6C),
    "313233343536373839": (0x4B, 0xDF),  # "123456789", the catalogue's check value
}


@pytest.mark.parametrize(("hexdata", "expected"), CRC_VECTORS.items())
def test_crc_routines_give_the_published_values(hexdata: str, expected: tuple[int, int]) -> None:
    data = bytes.fromhex(hexdata)
    assert (e2e.crc.calculate_crc8(data), e2e.crc.calculate_crc8_h2f(data)) == expected
    assert (sae_j1850(data), h2f(data)) == expected  # and the model, independently


def test_profile1_example_frames() -> None:
    """Data ID 0x123, zero payload, counters 0 and 1, both bytes of the Data ID."""
    frame = bytearray(8)
    e2e.p01.e2e_p01_protect(frame, 0x123, increment_counter=False)
    assert bytes(frame) == bytes.fromhex("cc00000000000000")
    e2e.p01.e2e_p01_protect(frame, 0x123, increment_counter=True)
    assert bytes(frame) == bytes.fromhex("9101000000000000")
    assert model_p01(bytes(frame), 0x123, "both") == 0x91


payloads = st.binary(min_size=3, max_size=8)


@settings(max_examples=300, deadline=None)
@given(
    payload=payloads,
    data_id=st.integers(0, 0x0FFF),
    mode=st.sampled_from(sorted(DATA_ID_MODES)),
    data=st.data(),
)
def test_library_profile1_agrees_with_the_model(
    payload: bytes, data_id: int, mode: str, data: st.DataObject
) -> None:
    offset = data.draw(st.integers(0, len(payload) - 2))
    length = data.draw(st.sampled_from([0, *range(offset + 2, len(payload) + 1)]))
    frame = bytearray(payload)
    frame[offset + 1] &= 0xF0 | 0x0D  # a counter below 14, so that one increment stays in range
    e2e.p01.e2e_p01_protect(
        frame,
        data_id,
        data_id_mode=DATA_ID_MODES[mode],
        length=length,
        offset=offset,
        increment_counter=True,
    )
    assert frame[offset] == model_p01(bytes(frame), data_id, mode, offset, length)


@settings(max_examples=300, deadline=None)
@given(payload=payloads, ids=st.binary(min_size=16, max_size=16), data=st.data())
def test_library_profile2_agrees_with_the_model(
    payload: bytes, ids: bytes, data: st.DataObject
) -> None:
    length = data.draw(st.sampled_from([0, *range(2, len(payload) + 1)]))
    frame = bytearray(payload)
    e2e.p02.e2e_p02_protect(frame, ids, length=length, increment_counter=True)
    assert frame[0] == model_p02(bytes(frame), ids, length)


# -- the gateway's protector, checked by the library ---------------------------------------

P1 = E2EProfile(profile=1, data_id=0x1A0, offset=6)
P2 = E2EProfile(profile=2, data_id_list=bytes(range(0x40, 0x50)))


@pytest.mark.parametrize("profile", [P1, P2], ids=["profile1", "profile2"])
def test_protector_output_passes_the_librarys_check(profile: E2EProfile) -> None:
    tx = E2EProtector(profile, 8)
    counters = []
    for k in range(40):
        frame = bytearray([k, 2 * k, 3, 4, 5, 6, 0xA0, 0xB0])
        frame[profile.offset + 1] = 0xB0  # the counter's byte: its upper nibble is payload
        tx.protect(frame)
        if profile.profile == 1:
            assert e2e.p01.e2e_p01_check(frame, 0x1A0, offset=6)
            assert frame[6] == model_p01(bytes(frame), 0x1A0, "both", offset=6)
        else:
            assert e2e.p02.e2e_p02_check(frame, profile.data_id_list)
            assert frame[0] == model_p02(bytes(frame), profile.data_id_list)
        assert frame[profile.offset + 1] & 0xF0 == 0xB0  # the counter's byte keeps its payload
        counters.append(frame[profile.offset + 1] & 0x0F)
    m = profile.modulus
    assert counters == [k % m for k in range(40)]


# -- the gateway's checker, fed by the library ---------------------------------------------


def library_frames(n: int, data_id: int = 0x1A0, profile: int = 1) -> list[bytes]:
    """``n`` consecutive frames protected by the library alone (counters 1, 2, ...)."""
    frame = bytearray(8)
    ids = P2.data_id_list
    out = []
    for k in range(n):
        frame[2] = k & 0xFF  # payload changes
        if profile == 1:
            e2e.p01.e2e_p01_protect(frame, data_id, increment_counter=True)
        else:
            e2e.p02.e2e_p02_protect(frame, ids, increment_counter=True)
        out.append(bytes(frame))
    return out


def judge(checker: E2EChecker, frames: list[bytes]) -> list[Reason]:
    return [checker.check(f) for f in frames]


def test_a_good_sequence_is_accepted_across_the_wrap() -> None:
    rx = E2EChecker(E2EProfile(profile=1, data_id=0x1A0), 8)
    assert judge(rx, library_frames(40)) == [Reason.OK] * 40  # wraps 14 -> 0 twice
    rx2 = E2EChecker(P2, 8)
    assert judge(rx2, library_frames(40, profile=2)) == [Reason.OK] * 40  # 15 -> 0


def test_corrupted_and_foreign_frames_fail_the_crc() -> None:
    frames = library_frames(4)
    rx = E2EChecker(E2EProfile(profile=1, data_id=0x1A0), 8)
    flipped = bytearray(frames[1])
    flipped[5] ^= 0x10
    foreign = library_frames(4, data_id=0x1A1)  # another sender's Data ID
    assert judge(rx, [frames[0], bytes(flipped), frames[1], foreign[2], frames[2]]) == [
        Reason.OK,
        Reason.CRC,
        Reason.OK,  # the corrupt frame left the counter where it was
        Reason.CRC,
        Reason.OK,
    ]


def test_a_stuck_or_replaying_sender_is_refused() -> None:
    """Probe: the bench sensors' counter was checked by nothing, a frozen sender went unseen."""
    f = library_frames(6)
    rx = E2EChecker(E2EProfile(profile=1, data_id=0x1A0), 8)
    assert judge(rx, [f[0], f[1], f[1], f[1], f[2]]) == [
        Reason.OK,
        Reason.OK,
        Reason.REPEATED,
        Reason.REPEATED,
        Reason.OK,
    ]
    # a replay of old frames interleaved with the live ones: nothing passes until it stops
    assert judge(rx, [f[0], f[3], f[1], f[4], f[5]]) == [
        Reason.JUMP,  # 3 -> 1 (mod 15): a jump of 13
        Reason.JUMP,
        Reason.JUMP,
        Reason.JUMP,
        Reason.OK,
    ]


def test_counter_jumps_and_the_tolerance() -> None:
    f = library_frames(10)
    strict = E2EChecker(E2EProfile(profile=1, data_id=0x1A0), 8)
    assert judge(strict, [f[0], f[2], f[3], f[6], f[7]]) == [
        Reason.OK,
        Reason.JUMP,  # one frame lost
        Reason.OK,  # resynchronised on the jumped-to counter
        Reason.JUMP,
        Reason.OK,
    ]
    lenient = E2EChecker(E2EProfile(profile=1, data_id=0x1A0, max_delta_counter=3), 8)
    assert judge(lenient, [f[0], f[2], f[3], f[6], f[7], f[8]]) == [Reason.OK] * 6
    assert judge(lenient, [f[1]]) == [Reason.JUMP]  # backwards is a big jump forwards
    lenient.reset()
    assert judge(lenient, [f[5]]) == [Reason.OK]  # after a reset: the CRC alone
    counts = dict(zip(REASONS, lenient.counts, strict=True))
    assert counts == {"ok": 7, "crc": 0, "repeated": 0, "jump": 1, "bad_counter": 0}


def test_profile1_counter_15_is_refused() -> None:
    frame = bytearray(8)
    frame[1] = 0x0F
    e2e.p01.e2e_p01_protect(frame, 0x1A0, increment_counter=False)  # a valid CRC, counter 15
    rx = E2EChecker(E2EProfile(profile=1, data_id=0x1A0), 8)
    assert rx.check(frame) is Reason.BAD_COUNTER
    assert rx.counter is None


@pytest.mark.parametrize(
    ("profile", "length", "message"),
    [
        (E2EProfile(profile=3), 8, "profile must be 0"),
        (E2EProfile(profile=0, counter_bits=9), 8, "must have 2..8 bits"),
        (E2EProfile(offset=7), 8, "does not fit a 8-byte frame"),
        (E2EProfile(length=9), 8, "length 9 must cover the header"),
        (E2EProfile(offset=4, length=5), 8, "length 5 must cover the header"),
        (E2EProfile(data_id=0x10000), 8, "data_id must be 0..65535"),
        (E2EProfile(data_id_mode="high"), 8, "data_id_mode must be one of both, alt, low"),
        (E2EProfile(data_id=0x1234, data_id_mode="nibble"), 8, "sends 12 bits"),
        (E2EProfile(profile=2, offset=2), 8, "profile 2 has its header at byte 0"),
        (E2EProfile(profile=2, data_id_list=b"x"), 8, "data_id_list must be 16 bytes"),
        (E2EProfile(max_delta_counter=15), 8, "max_delta_counter must be 1..14"),
        (E2EProfile(profile=2, max_delta_counter=0), 8, "max_delta_counter must be 1..15"),
    ],
)
def test_bad_profiles_are_refused(profile: E2EProfile, length: int, message: str) -> None:
    assert any(message in p for p in profile.problems(length)), profile.problems(length)
    with pytest.raises(ValueError, match=message):
        E2EChecker(profile, length)
    with pytest.raises(ValueError, match=message):
        E2EProtector(profile, length)


def test_wrong_payload_length_is_a_value_error() -> None:
    rx = E2EChecker(E2EProfile(), 8)
    with pytest.raises(ValueError, match="expected 8 bytes, got 7"):
        rx.check(bytes(7))


def test_alive_counter_alone() -> None:
    """Profile 0: a frame with a counter and no CRC (the bench sensors)."""
    rx = E2EChecker(E2EProfile(profile=0, counter_bits=4), 4)
    got = [rx.check_counter(c) for c in [3, 4, 5, 5, 5, 6, 9, 10, 15, 0, 16]]
    assert got == [
        Reason.OK,
        Reason.OK,
        Reason.OK,
        Reason.REPEATED,  # a frozen sender
        Reason.REPEATED,
        Reason.OK,
        Reason.JUMP,
        Reason.OK,
        Reason.JUMP,  # 10 -> 15
        Reason.OK,  # 15 -> 0 wraps
        Reason.BAD_COUNTER,  # not a 4-bit value
    ]
    with pytest.raises(ValueError, match="use check_counter"):
        rx.check(bytes(4))
    with pytest.raises(ValueError, match="cannot protect a frame"):
        E2EProtector(E2EProfile(profile=0), 4)
