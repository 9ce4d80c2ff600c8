"""The clock-free core: frames and times in, one voter bank step, outputs out.

``pipeline`` (decode into the sample table, the bank step, encode) and the stages
it is made of: ``routes`` (what each input id feeds), ``samples`` (the sample table,
timeouts, frame mode's readiness), ``events`` (the fault events of a step) and
``stats`` (the counters, the status frames' values);
``stepper`` (when to step: the slot grid, timer and frame modes, skipped slots, the
reload swap), ``reset`` (the Reset gate: who may Reset, and when) and ``scenario``
(input scenarios for the voter). The live loop, replay, sweeps and the tests drive
this layer with the same frames at the same times and get the same steps.

May import: the voter, the CAN edge's codec and DBC layout (``gateway.canbus.codec``,
``dbc``, ``e2e``), the config objects (``gateway.files.config``), ``gateway.errors``.
Never the bus, a file, the clock, the daemon, a tool or the CLI
(tests/test_layers.py checks it).
"""
