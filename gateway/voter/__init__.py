"""The four-signal voting algorithm of the paper, lane-batched in numpy.

One module per module of the paper's section 2, each citing its section:
:mod:`~gateway.voter.flagged` (2.3.1), :mod:`~gateway.voter.miscompare`
(2.3.2), :mod:`~gateway.voter.range` (2.3.3), :mod:`~gateway.voter.oscillation`
(2.3.4), :mod:`~gateway.voter.split` (2.3.5),
:mod:`~gateway.voter.consolidation` (2.4), :mod:`~gateway.voter.vote` (2.5) and
:mod:`~gateway.voter.fading` (2.6); :mod:`~gateway.voter.bank` runs them in the
order of docs/voter.md. Pure numpy: no CAN, no YAML, no clock.
"""

from __future__ import annotations

from pathlib import Path

from gateway.voter.bank import BankState, VoterBank, VoterOutput
from gateway.voter.params import Params


def load_params(path: str | Path) -> Params:
    """Read a parameter file (NOTES.md schema); the YAML reading lives at the edge."""
    from gateway.paramfile import load_params as _load

    return _load(path)


__all__ = ["BankState", "Params", "VoterBank", "VoterOutput", "load_params"]
