"""The daemon: the core on a real clock and a real bus, as ``quadvote run`` serves it.

``builder`` (a config built into a ``Gateway`` in one place), ``loop`` (the live loop
that runs it: waits on the bus, steps, sends, watchdog, signals, reload), ``rt``
(SCHED_FIFO, mlockall, affinity), ``sdnotify`` (the systemd notify protocol),
``reset_socket`` (the local Reset source) and ``record_writer`` (the record written
from a thread of its own, so that the loop does no file I/O).

The builder builds, the loop runs: ``loop`` imports ``builder``, never the reverse.
May import every layer below it; never a tool or the CLI (tests/test_layers.py
checks it).
"""
