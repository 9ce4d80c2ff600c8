"""Where a protected message's E2E header sits: a config's ``e2e:`` section against the DBC.

:mod:`gateway.canbus.e2e` protects and checks frames given an
:class:`~gateway.canbus.e2e.E2EProfile` and knows no DBC; this module finds the
CRC and counter signals the config names in the message and turns them into that
profile, or says what is wrong. The codec builds its protectors and checkers
from it, and the config check reports its problems, so the two never disagree.
"""

from __future__ import annotations

from cantools.database.can import Message, Signal

from gateway.canbus.dbc import find_signal, is_integer_signal, suggest
from gateway.canbus.e2e import E2EProfile
from gateway.files.config import E2EConfig, GatewayConfig


def _byte_of(sig: Signal, length: int = 8) -> int | None:
    """The byte whose low ``length`` bits the signal is exactly (either byte order), else
    None: an 8-bit signal filling a byte, or a 4-bit one its low nibble."""
    if sig.length != length:
        return None
    # the start bit is the LSB (Intel) or the MSB (Motorola) of the signal
    start_bit = 0 if sig.byte_order == "little_endian" else length - 1
    return sig.start // 8 if sig.start % 8 == start_bit else None


def e2e_profile(spec: E2EConfig, msg: Message) -> tuple[E2EProfile | None, list[tuple[str, str]]]:
    """The codec's profile for ``msg`` protected as ``spec``, or the problems (key, text).

    The header must sit where AUTOSAR puts it: the CRC an 8-bit signal filling one
    byte (byte 0 in profile 2), the counter the low nibble of the next byte. For
    the alive counter alone (profile 0) the counter is any unsigned 2..8-bit signal.
    """
    problems: list[tuple[str, str]] = []
    counter = find_signal(msg, spec.counter)
    if counter is None:
        names = [s.name for s in msg.signals]
        problems.append(
            (
                f"{spec.key}",
                f"counter signal {spec.counter!r} is not in message {msg.name}"
                f"{suggest(spec.counter, names)}",
            )
        )
        return None, problems
    if not is_integer_signal(counter) or counter.is_signed:
        problems.append((spec.key, f"counter signal {counter.name} must be an unsigned integer"))
        return None, problems
    if spec.profile == 0:
        profile = E2EProfile(
            profile=0, max_delta_counter=spec.max_delta_counter, counter_bits=counter.length
        )
    else:
        assert spec.crc is not None
        crc = find_signal(msg, spec.crc)
        if crc is None:
            names = [s.name for s in msg.signals]
            problems.append(
                (
                    spec.key,
                    f"CRC signal {spec.crc!r} is not in message {msg.name}"
                    f"{suggest(spec.crc, names)}",
                )
            )
            return None, problems
        offset = _byte_of(crc)
        if offset is None or crc.is_signed or not is_integer_signal(crc):
            problems.append(
                (
                    spec.key,
                    f"CRC signal {crc.name} must be an unsigned 8-bit signal filling one byte",
                )
            )
            return None, problems
        if _byte_of(counter, 4) != offset + 1:
            problems.append(
                (
                    spec.key,
                    f"counter signal {counter.name} must be the 4 low bits of byte "
                    f"{offset + 1}, the byte after the CRC (E2E profile {spec.profile})",
                )
            )
            return None, problems
        data_id = msg.frame_id if spec.data_id is None else spec.data_id
        if data_id > 0xFFFF:
            problems.append(
                (
                    spec.key,
                    f"the frame id {msg.frame_id:#x} does not fit a 16-bit Data ID: set data_id",
                )
            )
            return None, problems
        profile = E2EProfile(
            profile=spec.profile,
            offset=offset,
            data_id=data_id,
            data_id_mode=spec.data_id_mode,
            data_id_list=spec.data_id_list or bytes(16),
            max_delta_counter=spec.max_delta_counter,
        )
    problems += [(spec.key, text) for text in profile.problems(msg.length)]
    return (None if problems else profile), problems


def uses_e2e(config: GatewayConfig) -> bool:
    """Whether any input of ``config`` is E2E-protected (then Resets must be too)."""
    return any(s.e2e is not None for v in config.variables for s in v.sensors)
