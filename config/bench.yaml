# quadvote bench configuration: the three variables of dbc/quadvote.dbc on vcan0.
#
#   sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   quadvote check-config config/bench.yaml
#   quadvote run -c config/bench.yaml
#
# Paths are relative to this file. Output signal names follow the DBC's
# convention (<name>_Voted, <name>_Valid1 ...), so each output names only its message
# (and the frame id the DBC gives it: check-config verifies it, quadvote dbc uses it).
dbc: ../dbc/quadvote.dbc
bus:
  interface: socketcan      # any python-can interface name
  channel: vcan0
  fd: false
  options: {}               # passed to can.Bus as they are
rate_hz: 100
mode: timer                 # or "frame": vote as soon as every fresh sample is in
realtime:
  priority: null            # 1..99 for SCHED_FIFO (needs CAP_SYS_NICE)
  lock_memory: false
  cpus: null                # e.g. [2]
  cpu_dma_latency_us: null  # 0: CPUs never halt between cycles (lowest latency; needs root)
  freeze_gc: true           # no full garbage collections in the loop (docs/config.md)
record: bench.db            # maintenance record (SQLite, WAL)
status:                     # the heartbeat, then the health frame (docs/config.md)
  - {message: QV_Status, frame_id: 0x3F0}
  - {message: QV_Health, frame_id: 0x3F2}   # shed frames, outages, record drops ...
status_every: 1             # the status frames every N cycles (0: never)
late_threshold_s: null      # default: a tenth of the period
reset:
  message: QV_Reset
  signal: QV_ResetAll
  frame_id: 0x0A0           # the id dbc/generate.py (and quadvote dbc) give QV_Reset

variables:
  - name: AOA
    timeout_s: 0.03
    params: params/aoa.yaml
    sensors:
      - {message: AOA_1_Data, value: AOA_1_Value, validity: AOA_1_Valid}
      - {message: AOA_2_Data, value: AOA_2_Value, validity: AOA_2_Valid}
      - {message: AOA_3_Data, value: AOA_3_Value, validity: AOA_3_Valid}
      - {message: AOA_4_Data, value: AOA_4_Value, validity: AOA_4_Valid}
    output: {message: AOA_Vote, frame_id: 0x300}
    reset:
      - {message: QV_Reset, signal: QV_ResetAll}
      - {message: QV_Reset, signal: QV_Reset_AOA}

  - name: PITCH_RATE
    timeout_s: 0.03
    params: params/pitch_rate.yaml
    sensors:
      - {message: PITCH_RATE_1_Data, value: PITCH_RATE_1_Value, validity: PITCH_RATE_1_Valid}
      - {message: PITCH_RATE_2_Data, value: PITCH_RATE_2_Value, validity: PITCH_RATE_2_Valid}
      - {message: PITCH_RATE_3_Data, value: PITCH_RATE_3_Value, validity: PITCH_RATE_3_Valid}
      - {message: PITCH_RATE_4_Data, value: PITCH_RATE_4_Value, validity: PITCH_RATE_4_Valid}
    output: {message: PITCH_RATE_Vote, frame_id: 0x301}
    reset:
      - {message: QV_Reset, signal: QV_ResetAll}
      - {message: QV_Reset, signal: QV_Reset_PITCH_RATE}

  - name: AIRSPEED
    timeout_s: 0.03
    params: params/airspeed.yaml
    sensors:
      - {message: AIRSPEED_1_Data, value: AIRSPEED_1_Value, validity: AIRSPEED_1_Valid}
      - {message: AIRSPEED_2_Data, value: AIRSPEED_2_Value, validity: AIRSPEED_2_Valid}
      - {message: AIRSPEED_3_Data, value: AIRSPEED_3_Value, validity: AIRSPEED_3_Valid}
      - {message: AIRSPEED_4_Data, value: AIRSPEED_4_Value, validity: AIRSPEED_4_Valid}
    output: {message: AIRSPEED_Vote, frame_id: 0x302}
    reset:
      - {message: QV_Reset, signal: QV_ResetAll}
      - {message: QV_Reset, signal: QV_Reset_AIRSPEED}
