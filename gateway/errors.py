"""The package's one exception tree.

Every error the user can cause derives from :class:`QuadvoteError`; the CLI
turns it into ``error: <message>`` and a non-zero exit (a traceback only under
``--debug``). Messages are one line and name what is wrong: the file, the key
or line, the value.

    QuadvoteError
     +-- ConfigError          a configuration or parameter file is wrong
     |    +-- ParamsError     a voter parameter (docs/voter.md, the parameter file) is wrong
     |    +-- DbcError        the DBC database, or a name looked up in it
     +-- InputError           malformed input data (a CSV line, a log file)
     +-- BusError             the CAN interface cannot be opened or used
     +-- RecordError          the maintenance record (SQLite) cannot be used
     +-- LocalResetError      the local Reset socket (quadvote reset) cannot be set up or reached
     +-- FleetError           a Dask cluster for a sweep or a fleet replay cannot be had or used
"""

from __future__ import annotations


class QuadvoteError(Exception):
    """Base of every error quadvote raises on purpose."""


class ConfigError(QuadvoteError):
    """A configuration file, or one of its keys, is wrong."""


class ParamsError(ConfigError):
    """A voter parameter is missing, unknown or out of its allowed range."""


class DbcError(ConfigError):
    """The DBC file cannot be read, or a message or signal is not in it."""


class InputError(QuadvoteError):
    """Input data (a CSV row, a log line) is malformed."""


class BusError(QuadvoteError):
    """A CAN interface cannot be opened or used."""


class RecordError(QuadvoteError):
    """The maintenance record cannot be opened or written."""


class LocalResetError(QuadvoteError):
    """The local Reset socket cannot be set up (the daemon) or reached (``quadvote reset``)."""


class FleetError(QuadvoteError):
    """A Dask cluster for a sweep or a fleet replay cannot be used (the extra missing,
    unreachable, mismatched)."""


def printable(text: str) -> str:
    """``text`` with every character that is not printable escaped as Python writes it
    (``\\x1b``, ``\\n``, ``\\u200b``): an error line is one line, and a control byte in a
    file name or a value must not drive the terminal it is printed on."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
