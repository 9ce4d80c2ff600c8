"""The gateway configuration: YAML -> one frozen, validated :class:`GatewayConfig`.

Everything is read through :class:`gateway.files.schema.Section`, so every bad key is
a one-line :class:`ConfigError` naming the file and the key path
(``variables[1].sensors[2].value``; list indices count from 0, as in YAML
path tools). Unknown keys are errors. Relative paths (``dbc``, ``record``, a
``params`` file) are relative to the config file, so a config directory can be
moved as a whole.

This package checks what the YAML alone can tell; whether the named messages
and signals exist and fit is :mod:`gateway.canbus.check`'s job (``quadvote check-config``
runs both).

``dbc`` names one DBC file or a list of them (messages are looked up across
all); ``dbc_strict: false`` loads them as cantools' non-strict mode does. A
sensor's ``validity`` is a signal of the value's message, a ``{message, signal}``
mapping (a message of its own, with its own freshness), or ``null`` (the lane is
valid whenever its value is fresh); docs/config.md has the worked examples.

Output signal names default to the bench DBC's convention, ``<prefix>_Voted``,
``<prefix>_Valid1`` ... with ``prefix`` the variable's name, so a DBC that follows
it needs only ``output: {message: ...}``. A name given explicitly must exist in
the DBC; a defaulted optional one (faded, fault bits, counter ...) is simply not
sent when the message has no such signal. ``null`` switches an optional one off.

One module per section of the file, so that a reader finds a key's rules in one
place: ``top`` (the top level, ``realtime`` and :class:`GatewayConfig`), ``buses``
(``bus``: one bus or a list of redundant ones, ``bus_status``),
``variables`` (the sensors, validity, parameters), ``outputs``, ``status`` (the
status frames and their roles), ``reset`` (the Reset sources and ``reset_policy``),
``e2e`` (the ``e2e`` mappings) and ``values`` (names, frame ids, paths and timeouts
that several sections read). This package is the entry point: import from here.
"""

from gateway.files.config.buses import BusConfig
from gateway.files.config.e2e import E2EConfig
from gateway.files.config.outputs import OutputConfig, OutputSignal
from gateway.files.config.reset import SignalRef
from gateway.files.config.status import (
    MAX_STATUS_MESSAGES,
    STATUS_ROLES,
    WRAPPING_STATUS,
    BusStatusConfig,
    E2EStatusConfig,
    StatusConfig,
    StatusRole,
)
from gateway.files.config.top import (
    MODES,
    GatewayConfig,
    RealtimeConfig,
    ReloadConfig,
    default_config,
    load_config,
    parse_config,
)
from gateway.files.config.variables import SensorConfig, ValidityRef, VariableConfig

__all__ = [
    "MAX_STATUS_MESSAGES",
    "MODES",
    "STATUS_ROLES",
    "WRAPPING_STATUS",
    "BusConfig",
    "BusStatusConfig",
    "E2EConfig",
    "E2EStatusConfig",
    "GatewayConfig",
    "OutputConfig",
    "OutputSignal",
    "RealtimeConfig",
    "ReloadConfig",
    "SensorConfig",
    "SignalRef",
    "StatusConfig",
    "StatusRole",
    "ValidityRef",
    "VariableConfig",
    "default_config",
    "load_config",
    "parse_config",
]
