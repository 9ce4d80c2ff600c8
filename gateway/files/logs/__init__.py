"""Recorded CAN logs: reading them (:mod:`gateway.files.logs.read`) and writing them.

The public names are re-exported here; see docs/replay.md for the policies.
"""

from gateway.files.logs.read import (
    BACK_LIMIT_S,
    FORMATS,
    LogReport,
    LogSet,
    LogSource,
    channel_name,
    iter_frames,
    log_format,
    read_logs,
)

__all__ = [
    "BACK_LIMIT_S",
    "FORMATS",
    "LogReport",
    "LogSet",
    "LogSource",
    "channel_name",
    "iter_frames",
    "log_format",
    "read_logs",
]
