# quadvote bench configuration on two redundant buses: the three variables of
# dbc/quadvote.dbc, every sensor heard on vcan0 (bus A) and vcan1 (bus B).
#
#   sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   sudo ip link add dev vcan1 type vcan && sudo ip link set up vcan1
#   quadvote check-config config/bench-dual.yaml
#   quadvote run -c config/bench-dual.yaml
#
# Every sensor is accepted from both buses (a sensor's `buses: [A]` would take it
# from A alone); the newest frame from either bus is its sample and the copy on the
# other bus counts once. Outputs and status frames go out on both buses (an
# output's `buses: [B]` would send it on B alone). The bus status frame (QV_BusStatus,
# one page per bus) reports each bus's frames, errors, outages, bus-off and silent
# time (docs/config.md, "Redundant buses").
dbc: ../dbc/quadvote.dbc
bus:
  - name: A
    interface: socketcan
    channel: vcan0
    fd: false
    resume_s: 0.5
    log_channel: [1, vcan0]   # BLF/ASC channel 1 and candump's vcan0 are bus A (the default)
  - name: B
    interface: socketcan
    channel: vcan1
    fd: false
    resume_s: 0.5
    log_channel: [2, vcan1]
rate_hz: 100
mode: timer                 # or "frame": vote as soon as every fresh sample is in
realtime:
  priority: null            # 1..99 for SCHED_FIFO (needs CAP_SYS_NICE)
  lock_memory: false
  cpus: null                # e.g. [2]
  cpu_dma_latency_us: null  # 0: CPUs never halt between cycles (lowest latency; needs root)
  freeze_gc: true           # no full garbage collections in the loop (docs/config.md)
record: bench-dual.db       # maintenance record (SQLite, WAL)
status:                     # the heartbeat, then the health frame (docs/config.md)
  - {message: QV_Status, frame_id: 0x3F0}
  - {message: QV_Health, frame_id: 0x3F2}   # shed frames, outages, record drops ...
bus_status: {message: QV_BusStatus, frame_id: 0x3F3}   # a page per bus, with the status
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
