# The paper's section 4 test (Oliveira & Galvao, "A four-signal voting algorithm for
# aircraft redundant sensors", section 4) as sensor frames of the variable AOA.
#
#   quadvote simulate config/scenarios/paper.yaml -c config/bench.yaml -o paper.blf
#
# The same inputs as gateway.core.scenario.paper_section4, cycle for cycle and bit for bit:
# initial values 3.4, 3.2, 3.0, 2.9; at 4.5 s a 0.1 s peak of 3.0 on signal 2; from 5 s
# a drift of signal 2 reaching 8.0 at 9 s, where it recovers to 3.2; from 12.5 s an
# oscillation of signal 3, amplitude 2.5 at 1 rad/s (below the 4..49 rad/s band); at
# 30 s signal 1 freezes at zero; at 35 s signal 2 saturates at the upper limit 10.
# Every validity bit stays 1 and no Reset is sent.
description: the paper's section 4 acceptance scenario
duration_s: 40
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    sensors:
      - value: {kind: constant, value: 3.4}
        faults:
          - {kind: freeze, start_s: 30, value: 0.0}
      - value: {kind: constant, value: 3.2}
        faults:
          - {kind: spike, start_s: 4.5, end_s: 4.6, value: 3.0}
          - {kind: drift, start_s: 5, end_s: 9, to: 8.0}
          - {kind: saturation, start_s: 35, limit: 10.0}
      - value: {kind: constant, value: 3.0}
        faults:
          - {kind: oscillation, start_s: 12.5, amplitude: 2.5, rad_s: 1.0}
      - value: {kind: constant, value: 2.9}
