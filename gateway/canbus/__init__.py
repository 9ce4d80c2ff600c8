"""The CAN edge: everything that knows a frame, a bus or a DBC file.

``bus`` (opening the python-can bus, select-based receive, send), ``clock`` (the
timebase the bus stamps arrivals with), ``dbc`` (loading the DBC and checking the
config against it), ``codec`` (decode of input frames, encode of output and status
frames) and its private ``_fastpath``, ``dbcgen`` (the DBC ``quadvote dbc`` writes),
``e2e`` (AUTOSAR E2E protection).

May import: the voter's role table, the config objects (``gateway.files``),
``gateway.errors``, python-can and cantools. Never the core, the daemon, a tool or
the CLI (tests/test_layers.py checks it).
"""
