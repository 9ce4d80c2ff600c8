"""The bus status frame: one page per bus of the config, the health of each bus.

The health frame has no room left for counters per bus (its 64 bits are taken), so
a config with redundant buses reports them in a multiplexed frame of its own, like
the E2E status frame: ``<prefix>_BusPage`` (the bus's position in the ``bus`` list,
from 0) selects the page, and each page carries that bus's

* ``<prefix>_<bus>_Up``: 1 while the bus carries frames (live: its interface is
  there, and it is not silent after having been heard),
* ``<prefix>_<bus>_BusOff``: the controller reported bus-off and nothing was
  heard from it since,
* ``<prefix>_<bus>_Frames``: frames received on it (wraps at 65536),
* ``<prefix>_<bus>_Errors``: error frames and receive errors,
* ``<prefix>_<bus>_Disconnects``: outages of its interface,
* ``<prefix>_<bus>_BusOffCount``: bus-off reports,
* ``<prefix>_<bus>_SilentMs``: milliseconds since its newest frame (65535: that or
  longer, or never heard).

The counters saturate but ``Frames``. One page goes out with every status frame,
the next bus's each time. ``quadvote dbc`` writes the frame
(:func:`gateway.canbus.dbcgen.bus_status_message`) and check-config checks it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import can
from cantools.database.can import Database

from gateway.canbus.codec import RawSpec, make_frame
from gateway.files.config import GatewayConfig


@dataclass(frozen=True)
class BusField:
    """One signal of a page of the bus status frame (``<prefix>_<bus>_<suffix>``)."""

    name: str  # the key of the values the encoder is given
    suffix: str
    start: int
    bits: int
    text: str
    choices: tuple[tuple[int, str], ...] = ()
    wraps: bool = False


#: the page number's width: it tells apart gateway.files.config.buses.MAX_BUSES buses
BUS_PAGE_BITS = 4
BUS_PAGE_FIELDS: tuple[BusField, ...] = (
    BusField(
        "up",
        "Up",
        4,
        1,
        "The bus carries frames (its interface is there, it is not silent).",
        ((0, "Lost"), (1, "Up")),
    ),
    BusField(
        "bus_off_now",
        "BusOff",
        5,
        1,
        "Controller reported bus-off, not heard from since.",
        ((0, "BusOn"), (1, "BusOff")),
    ),
    BusField("frames", "Frames", 8, 16, "Frames received on this bus (wraps).", wraps=True),
    BusField("errors", "Errors", 24, 8, "Error frames and receive errors on this bus."),
    BusField("disconnects", "Disconnects", 32, 8, "Outages of this bus's interface."),
    BusField("bus_off", "BusOffCount", 40, 8, "Bus-off reports of this bus's controller."),
    BusField(
        "silent_ms",
        "SilentMs",
        48,
        16,
        "Milliseconds since this bus's newest frame (65535: that or more, or never heard).",
    ),
)


def bus_signal(prefix: str, bus: str, field: BusField) -> str:
    """The name of ``field``'s signal on the page of ``bus``."""
    return f"{prefix}_{bus}_{field.suffix}"


def bus_mux(prefix: str) -> str:
    return f"{prefix}_BusPage"


class BusStatusEncoder:
    """The bus status frame's pages, the next bus's at each :meth:`encode`."""

    def __init__(self, config: GatewayConfig, db: Database) -> None:
        cfg = config.bus_status
        assert cfg is not None
        self.message = db.get_message_by_name(cfg.message)
        self.mux = bus_mux(cfg.prefix)
        #: per bus: [(field, signal name, raw maximum)]
        self.pages: list[list[tuple[BusField, str, int]]] = []
        for name in config.bus_names:
            page = []
            for f in BUS_PAGE_FIELDS:
                sig = self.message.get_signal_by_name(bus_signal(cfg.prefix, name, f))
                page.append((f, sig.name, int(RawSpec.of(sig).raw_hi)))
            self.pages.append(page)
        self.next = 0

    def encode(self, values: Sequence[Mapping[str, int]]) -> can.Message:
        """The next page, from ``values[bus]`` (keys: the fields' names)."""
        page = self.next
        self.next = (page + 1) % len(self.pages)
        got = values[page]
        d: dict[str, int] = {self.mux: page}
        for f, signal, top in self.pages[page]:
            x = int(got.get(f.name, 0))
            d[signal] = x % (top + 1) if f.wraps else min(max(x, 0), top)
        return make_frame(self.message, self.message.encode(d, scaling=False, strict=False))
