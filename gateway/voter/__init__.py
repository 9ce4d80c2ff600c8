"""The four-signal voting algorithm, lane-batched in numpy.

Oliveira & Galvão, "A four-signal voting algorithm for aircraft redundant
sensors", section 2. One module per module of the paper, each citing its
section: :mod:`~gateway.voter.flagged` (2.3.1), :mod:`~gateway.voter.miscompare`
(2.3.2), :mod:`~gateway.voter.range` (2.3.3), :mod:`~gateway.voter.oscillation`
(2.3.4), :mod:`~gateway.voter.split` (2.3.5),
:mod:`~gateway.voter.consolidation` (2.4), :mod:`~gateway.voter.vote` (2.5) and
:mod:`~gateway.voter.fading` (2.6); :mod:`~gateway.voter.bank` runs them in the
order of docs/voter.md.

Pure numpy: this package imports nothing but itself and numpy (no CAN, no YAML,
no clock, not even the rest of ``gateway``). The parameter file is read at the
edge, by :func:`gateway.files.paramfile.load_params`.
"""

from __future__ import annotations

from gateway.voter.bank import BankState, VoterBank, VoterOutput
from gateway.voter.params import Params

__all__ = ["BankState", "Params", "VoterBank", "VoterOutput"]
