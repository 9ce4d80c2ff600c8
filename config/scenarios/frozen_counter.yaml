# E2E, a stuck transmitter: sensor 4 re-sends the same alive counter from 5 s to 7 s
# (its value and CRC still right: a sender whose cycle stopped, or a replay). Run it on
# config/bench-e2e.yaml: each repeat is input validity 0 (reason repeated), so sensor
# 4 is declared a flagged fault (2.3.1) and voted out; from 7 s the counter moves on
# by one and the frames pass again.
description: E2E alive counter frozen
duration_s: 15
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    sensors:
      - {}
      - {offset: -0.1}
      - {offset: 0.05}
      - faults: [{kind: frozen_counter, start_s: 5, end_s: 7}]
