# The vcan bench suite's copy of config/bench.yaml, slowed to 5 Hz (tests/bench/).
#
# The suite runs in a QEMU guest without KVM where this machine has no CAN. There
# the loop costs about 56 ms of CPU per cycle with these three variables (p50;
# 120 times the host's), so neither the bench's 100 Hz nor 10 Hz holds on a
# shared machine; 5 Hz does. The voter parameters are in seconds, so persistence,
# healing and filter times stay what they are; what changes, and why, is marked
# "5 Hz:". tests/bench/test_config5.py checks that nothing else differs from
# config/bench.yaml.
dbc: ../../../dbc/quadvote.dbc
bus:
  interface: socketcan      # any python-can interface name
  channel: vcan0
  fd: false
  options: {}               # passed to can.Bus as they are
rate_hz: 5                  # 5 Hz: an emulated CPU cannot hold the bench's 100 Hz
mode: timer                 # or "frame": vote as soon as every fresh sample is in
realtime:
  priority: null            # 1..99 for SCHED_FIFO (needs CAP_SYS_NICE)
  lock_memory: false
  cpus: null                # e.g. [2]
  cpu_dma_latency_us: null  # 0: CPUs never halt between cycles (lowest latency; needs root)
  freeze_gc: true           # no full garbage collections in the loop (docs/config.md)
record: bench5.db           # maintenance record (SQLite, WAL)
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
    timeout_s: 0.6             # 5 Hz: three cycles, as 0.03 s is at 100 Hz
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
    timeout_s: 0.6             # 5 Hz: three cycles, as 0.03 s is at 100 Hz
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
    timeout_s: 0.6             # 5 Hz: three cycles, as 0.03 s is at 100 Hz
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
