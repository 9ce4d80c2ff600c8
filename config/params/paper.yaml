# Voter parameters of the section 4 test of Oliveira & Galvao, "A four-signal
# voting algorithm for aircraft redundant sensors". The paper gives: rate 100 Hz,
# upper limit 10, instantaneous threshold 2, persistent ON/OFF 1.5/1.0, filter
# time constant 2 s, band 4..49 rad/s, healing time 10 s; the others are the
# project's example values (docs/voter.md). A voter parameter file: check it
# with `quadvote check-config --params FILE`.
rate_hz: 100
flagged:
  window_cycles: 10
  min_valid_cycles: 8
range:
  lower: -10.0
  upper: 10.0
  persistence_s: 0.2
miscompare:
  instant_threshold: 2.0
  persistent_on: 1.5
  persistent_off: 1.0
  filter_tau_s: 2.0
oscillation:
  band_low_rad_s: 4.0
  band_high_rad_s: 49.0
  amplitude_threshold: 1.0
  window_s: 2.0
  confirm_s: 1.0
split:
  small_threshold: 0.2
  large_threshold: 2.0
  persistence_s: 0.5
consolidation:
  healing_s: 10.0
  persistence_s: 0.0
fading:
  transition_s: 0.5
reacquisition:              # not in the paper (R-D-21): optional, these are the defaults
  enabled: true             # every input validity 0 for longer than time_s: the next
  time_s: 0.1               # cycle with a valid signal starts as at power-on
