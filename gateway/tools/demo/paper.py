"""What the paper's section 4 reports, and where its scenario is.

Section 4 of Oliveira & Galvão, "A four-signal voting algorithm for aircraft
redundant sensors" is the acceptance test: the inputs (its Fig. 2, given in the
text) are the simulator's ``paper-scenario.yaml`` (the embedded copy of
``config/scenarios/paper.yaml``), and the text gives the time of most of the
voter's responses. :data:`SECTION4` holds those times as the paper states them,
so the demo can print each event beside the paper's time for it. They are the
paper's words, not results: the voter's times come from the run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from gateway.tools.simulate import ScenarioSpec, load_scenario

#: the embedded scenario (a copy of config/scenarios/paper.yaml, kept equal by a test)
SCENARIO = Path(__file__).resolve().parents[2] / "data" / "paper-scenario.yaml"

#: how far a time may be from the paper's and still count as the paper's (the paper
#: gives them to 0.1 s, some "around"); the same tolerance as the section 4 tests
TOLERANCE_S = 0.3


@dataclass(frozen=True)
class Reported:
    """A response of the voter whose time section 4 gives.

    ``what``: ``inst`` (an episode of instantaneous miscompare) or ``<role> <state>``
    of a fault event (``miscompare declared``, ``valid restored``); ``nth``: which
    occurrence on that signal (1 = the first). ``paper``: the time as printed
    (``~`` where the paper says "around"); ``t``: the same as a number, None where
    the paper gives none ("a few seconds later"). ``note``: where the run and the
    paper's text part, and why.
    """

    signal: int
    what: str
    nth: int
    paper: str
    t: float | None
    note: str = ""


SECTION4: tuple[Reported, ...] = (
    Reported(2, "inst", 1, "4.5", 4.5),
    Reported(2, "inst", 2, "~6.7", 6.7),
    Reported(2, "miscompare declared", 1, "7.6", 7.6),
    Reported(2, "miscompare cleared", 1, "~11.5", 11.5),
    Reported(
        3,
        "miscompare declared",
        1,
        "~17.5",
        17.5,
        note="the paper's text says quality 3 here; S2 is still healing, so only S1 and S4 "
        "are voted: 2",
    ),
    Reported(2, "valid restored", 1, "21.5", 21.5),
    Reported(1, "inst", 1, "30", 30.0),
    Reported(
        1,
        "miscompare declared",
        1,
        "later",
        None,
        note='the paper gives no time: "a few seconds later"',
    ),
    Reported(2, "miscompare declared", 2, "~36", 36.0),
    Reported(4, "miscompare declared", 1, "~36", 36.0),
)


def paper_scenario() -> ScenarioSpec:
    """The section 4 scenario, for :class:`gateway.tools.simulate.Simulation`."""
    return load_scenario(SCENARIO)
