# E2E, a corrupted frame: sensor 2's frames leave with a wrong CRC from 4 s to 6 s (a
# fault inside the node, after its own checks), and one in ten of sensor 3's from 10 s
# to 14 s. Run it on config/bench-e2e.yaml (the sensors' frames E2E-protected, profile
# 1): each such frame is input validity 0 (reason crc), and so is the first good frame
# after it, a counter jump (the sender went on counting; max_delta_counter 1 lets no
# frame be lost). Sensor 2 is declared a flagged fault (2.3.1) within three cycles and
# voted out; sensor 3 is declared whenever two bad frames come within a few cycles (4
# invalid samples in the window of 10), and cleared once the window is clean again.
description: E2E frames with a wrong CRC
duration_s: 20
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    sensors:
      - {}
      - faults: [{kind: bad_crc, start_s: 4, end_s: 6}]
      - faults: [{kind: bad_crc, start_s: 10, end_s: 14, probability: 0.1}]
      - {offset: 0.05}
