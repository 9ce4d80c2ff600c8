"""The ``e2e`` mapping of a variable, an output or a Reset source: which AUTOSAR E2E
profile protects a message and which signals carry its header.

Checked here as far as the YAML tells; gateway.canbus.e2e does the checking of frames
and the DBC checks that the signals exist.
"""

from __future__ import annotations

from dataclasses import dataclass

from gateway.files.config.values import dbc_name
from gateway.files.schema import Section


@dataclass(frozen=True)
class E2EConfig:
    """End-to-end protection of one message (gateway.canbus.e2e; docs/e2e.md).

    ``profile``: 1 or 2 (AUTOSAR E2E, CRC and alive counter), or 0 for the alive
    counter alone (``profile: alive``). ``data_id`` None: the message's frame id.
    ``crc``/``counter``: the DBC signals of the header (``crc`` None for profile 0).
    """

    profile: int
    max_delta_counter: int
    data_id_mode: str
    data_id: int | None
    data_id_list: bytes
    crc: str | None
    counter: str
    key: str


_E2E_PROFILES = {1: 1, 2: 2, "alive": 0}


def parse_e2e(
    s: Section,
    prefix: str,
    signal_keys: bool,
    crc: str | None = None,
    counter: str | None = None,
    data_id: int | None = None,
) -> E2EConfig:
    """An ``e2e`` mapping; ``signal_keys``: it may name ``crc``, ``counter`` and ``data_id``
    itself (a Reset source, an output), else those come from the sensor."""
    raw = s.raw("profile")
    if isinstance(raw, bool) or raw not in _E2E_PROFILES:
        raise s.fail("profile", "must be 1, 2 or alive", raw)
    profile = _E2E_PROFILES[raw]
    modulus = 15 if profile == 1 else 16
    delta = s.integer("max_delta_counter", 1, ge=1, le=modulus - 1)
    mode = s.string("data_id_mode", "both", choices=("both", "alt", "low", "nibble"))
    id_list = b""
    if profile == 2:
        items = s.listing("data_id_list")
        if len(items) != 16 or any(
            isinstance(b, bool) or not isinstance(b, int) or not 0 <= b <= 255 for b in items
        ):
            raise s.fail("data_id_list", "must list 16 bytes (0..255)", items)
        id_list = bytes(items)
    elif s.has("data_id_list"):
        raise s.fail("data_id_list", "is for profile 2", s.raw("data_id_list"))
    if signal_keys:
        if s.raw("data_id", None) is not None:
            data_id = s.integer("data_id", ge=0, le=0xFFFF)
        crc = dbc_name(s, "crc", f"{prefix}_CRC") if profile else None
        counter = dbc_name(s, "counter", f"{prefix}_Counter")
    if profile == 0 and s.has("data_id_mode"):
        raise s.fail("data_id_mode", "is for profiles 1 and 2 (alive has no CRC)")
    s.done()
    assert counter is not None
    return E2EConfig(profile, delta, mode, data_id, id_list, crc, counter, s.path)
