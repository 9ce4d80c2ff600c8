"""What the virtual-time and the live kits share: a built gateway, and its outputs decoded
as a receiver on the bus would decode them."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import can

from gateway.canbus.codec import decode
from gateway.daemon.builder import Gateway
from gateway.files.config import GatewayConfig


class Built:
    """Something around a :class:`gateway.daemon.builder.Gateway` (attribute ``gw``)."""

    gw: Gateway

    @property
    def config(self) -> GatewayConfig:
        return self.gw.config

    @property
    def db(self) -> Any:
        return self.gw.db

    def decode(self, frames: Iterable[can.Message], variable: int = 0) -> list[dict]:
        """The output frames of one variable among ``frames``, decoded, in order."""
        msg = self.db.get_message_by_name(self.config.variables[variable].output.message)
        return [decode(msg, bytes(f.data)) for f in frames if f.arbitration_id == msg.frame_id]
