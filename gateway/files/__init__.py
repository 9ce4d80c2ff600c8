"""Files and config: what the gateway reads from and writes to disk, as values.

``config`` (the frozen, validated ``GatewayConfig``; a package, one module per section
of the file), ``schema`` (key-by-key validation of parsed YAML), ``yamlfile`` and
``paramfile`` (YAML and voter parameter files), ``csvio`` (the cycle-by-cycle CSV),
``record`` (the SQLite maintenance record), ``logs`` (reading recorded CAN logs,
writing outputs atomically, never over an input) and ``bounded`` (only regular files,
at most a size per kind: no file makes a command hang).

May import: the voter's parameters and role table, the core's value types
(``gateway.core.reset``'s policies, ``gateway.core.scenario``), ``gateway.errors``.
Never the bus, the daemon, a tool or the CLI (tests/test_layers.py checks it).
"""
