"""The tools: what an engineer runs beside or instead of the daemon.

``replay`` (logs through the stepping core in log time), ``play`` (a log onto a live
bus at its pace), ``plot`` (the paper's figures of a replay), ``simulate``
(fault-injection scenarios as sensor frames), ``sweep`` (parameter sweeps) and
``demo`` (``quadvote demo``).

May import every layer below it; never the CLI (tests/test_layers.py checks it).
"""
