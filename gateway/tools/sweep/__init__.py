"""Parameter sweeps: many voter parameter sets over recorded logs, scored and ranked.

The paper's thresholds and times are tuned against recordings (Oliveira & Galvão,
"A four-signal voting algorithm for aircraft redundant sensors", §2.2 and §5). A
sweep takes a grid of parameter sets for one variable (:mod:`gateway.tools.sweep.grid`),
decodes each log once through the gateway's own decode and stepping core
(:mod:`gateway.tools.sweep.capture`), steps every set as a lane of one voter bank on
those inputs and measures it against the simulator's ground truth where there is
one (:mod:`gateway.tools.sweep.score`), in this process or on Dask workers
(:mod:`gateway.tools.sweep.engine`, :mod:`gateway.tools.sweep.fleet`), and writes the ranking
(:mod:`gateway.tools.sweep.run`, :mod:`gateway.tools.sweep.report`). docs/sweep.md and
docs/fleet.md.
"""

from gateway.tools.sweep.grid import Grid, load_grid, parse_grid
from gateway.tools.sweep.run import SweepResult, sweep
from gateway.tools.sweep.score import Scoring

__all__ = ["Grid", "Scoring", "SweepResult", "load_grid", "parse_grid", "sweep"]
