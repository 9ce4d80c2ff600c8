# The embedded default of `quadvote demo`: no hardware, python-can's virtual bus,
# the embedded copy of dbc/quadvote.dbc and the paper's section 4 parameters.
dbc: quadvote.dbc
bus:
  interface: virtual
  channel: quadvote-demo
rate_hz: 100
mode: timer
status: QV_Status
reset:
  message: QV_Reset
  signal: QV_ResetAll

variables:
  - name: AOA
    timeout_s: 0.03
    params: paper.yaml
    sensors:
      - {message: AOA_1_Data, value: AOA_1_Value, validity: AOA_1_Valid}
      - {message: AOA_2_Data, value: AOA_2_Value, validity: AOA_2_Valid}
      - {message: AOA_3_Data, value: AOA_3_Value, validity: AOA_3_Valid}
      - {message: AOA_4_Data, value: AOA_4_Value, validity: AOA_4_Valid}
    output: {message: AOA_Vote}
    reset:
      - {message: QV_Reset, signal: QV_ResetAll}
      - {message: QV_Reset, signal: QV_Reset_AOA}
