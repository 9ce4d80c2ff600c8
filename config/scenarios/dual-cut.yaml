# Two redundant buses (config/bench-dual.yaml): every AOA sensor on bus A and bus B,
# B's copies 0.2 ms after A's; bus A cut from 10 s to 12 s (a wire cut: nothing on
# A), then a babbling node on B from 20 s to 21 s (id 0x001 at 5 kHz). With every
# sensor on both buses, the vote keeps quality 4 throughout: the cut costs no
# cycle, the flood is shed on B alone.
#
#   quadvote simulate config/scenarios/dual-cut.yaml -c config/bench-dual.yaml -o dual.blf
#   quadvote replay dual.blf -c config/bench-dual.yaml -o out/
description: a bus cut and a babbling node on two redundant buses
duration_s: 30
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    sensors:
      - {offset: 0.1}
      - {offset: 0.0}
      - {offset: -0.1}
      - {offset: 0.05}
buses:
  A:
    cut: {start_s: 10, end_s: 12}
  B:
    delay_s: 0.0002
    babble: {start_s: 20, end_s: 21, id: 0x001, rate_hz: 5000}
