"""``quadvote monitor``: a live, voter-aware view of a running bench, from the bus alone.

* :mod:`gateway.tools.monitor.frames`: the gateway's output, heartbeat, health and E2E
  status frames decoded role by role;
* :mod:`gateway.tools.monitor.model`: the view model, frames in and a frozen ``View``
  out, with no clock and no I/O (``observe`` is it as one pure function);
* :mod:`gateway.tools.monitor.lanes`: one lane's words and chart from the role table,
  the piece the demo's live view shares;
* :mod:`gateway.tools.monitor.render`: the ``View`` laid out for a terminal (rich);
* :mod:`gateway.tools.monitor.app`: the capture thread, ``--once``, ``--json``, keys.

Nothing is imported here, so that :mod:`~gateway.tools.monitor.lanes` costs the demo
only the role table, and rich is imported only by the screen. docs/monitor.md.
"""
