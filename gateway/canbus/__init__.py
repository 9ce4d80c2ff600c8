"""The CAN edge: everything that knows a frame, a bus or a DBC file.

``bus`` (opening the python-can bus, select-based receive, send), ``clock`` (the
timebase the bus stamps arrivals with), ``dbc`` (loading the DBC, layout look-ups),
``check`` with ``check_base``, ``check_inputs`` and ``check_outputs`` (checking the
config against the DBC), ``codec`` (decode of input frames, encode of output and
status frames) and its private ``_fastpath``, ``dbcgen`` (the frames ``quadvote dbc``
defines) and ``dbctext`` (the DBC text they are written as), ``e2e`` (AUTOSAR E2E
protection) and ``e2e_profile`` (where a message's E2E header sits).

May import: the voter's role table, the config objects and the bounded reading of
files (``gateway.files``), ``gateway.errors``, python-can and cantools. Never the
core, the daemon, a tool or the CLI (tests/test_layers.py checks it).
"""
