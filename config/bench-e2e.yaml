# quadvote bench configuration with end-to-end protection: config/bench.yaml's three
# variables, each sensor frame checked as AUTOSAR E2E profile 1 (CRC-8 SAE J1850 over
# the frame id as Data ID and the frame, 4-bit alive counter; docs/e2e.md).
#
#   quadvote check-config config/bench-e2e.yaml
#   quadvote simulate config/scenarios/bad_crc.yaml -c config/bench-e2e.yaml -o bad_crc.blf
#   quadvote replay -c config/bench-e2e.yaml bad_crc.blf -o out/
#   quadvote run -c config/bench-e2e.yaml
#
# The bench DBC's sensor frames carry the header (CRC in byte 0, counter in the low
# nibble of byte 1). dbc/quadvote_e2e.dbc adds what this config names and
# dbc/quadvote.dbc does not have, generated as `quadvote dbc` writes it: the
# protected Reset command QV_ResetE2E (with E2E inputs, a Reset from an unprotected
# frame is refused) and the E2E status frame QV_E2EStatus (one page per sensor: the
# newest verdict and the frames refused per reason). `quadvote reset` is the local
# Reset source, not held to E2E: the socket says who asked.
dbc: [../dbc/quadvote.dbc, ../dbc/quadvote_e2e.dbc]
bus:
  interface: socketcan
  channel: vcan0
rate_hz: 100
mode: timer
record: bench-e2e.db
status:                     # the heartbeat and the health frame, as config/bench.yaml
  - {message: QV_Status, frame_id: 0x3F0}
  - {message: QV_Health, frame_id: 0x3F2}
e2e_status: {message: QV_E2EStatus, frame_id: 0x3F1}
reset:
  message: QV_ResetE2E
  signal: QV_ResetE2E_All
  frame_id: 0x0A1
  e2e: {profile: 1}         # its CRC and counter: QV_ResetE2E_CRC, QV_ResetE2E_Counter

variables:
  - name: AOA
    timeout_s: 0.03
    params: params/aoa.yaml
    e2e:
      profile: 1
      max_delta_counter: 1  # no frame may be lost
    sensors:
      - {message: AOA_1_Data, value: AOA_1_Value, validity: AOA_1_Valid}
      - {message: AOA_2_Data, value: AOA_2_Value, validity: AOA_2_Valid}
      - {message: AOA_3_Data, value: AOA_3_Value, validity: AOA_3_Valid}
      - {message: AOA_4_Data, value: AOA_4_Value, validity: AOA_4_Valid}
    output: {message: AOA_Vote, frame_id: 0x300}

  - name: PITCH_RATE
    timeout_s: 0.03
    params: params/pitch_rate.yaml
    e2e: {profile: 1}
    sensors:
      - {message: PITCH_RATE_1_Data, value: PITCH_RATE_1_Value, validity: PITCH_RATE_1_Valid}
      - {message: PITCH_RATE_2_Data, value: PITCH_RATE_2_Value, validity: PITCH_RATE_2_Valid}
      - {message: PITCH_RATE_3_Data, value: PITCH_RATE_3_Value, validity: PITCH_RATE_3_Valid}
      - {message: PITCH_RATE_4_Data, value: PITCH_RATE_4_Value, validity: PITCH_RATE_4_Valid}
    output: {message: PITCH_RATE_Vote, frame_id: 0x301}

  - name: AIRSPEED
    timeout_s: 0.03
    params: params/airspeed.yaml
    e2e: {profile: 1}
    sensors:
      - {message: AIRSPEED_1_Data, value: AIRSPEED_1_Value, validity: AIRSPEED_1_Valid}
      - {message: AIRSPEED_2_Data, value: AIRSPEED_2_Value, validity: AIRSPEED_2_Valid}
      - {message: AIRSPEED_3_Data, value: AIRSPEED_3_Value, validity: AIRSPEED_3_Valid}
      - {message: AIRSPEED_4_Data, value: AIRSPEED_4_Value, validity: AIRSPEED_4_Valid}
    output: {message: AIRSPEED_Vote, frame_id: 0x302}
