# Voter parameters for angle of attack (deg), 100 Hz.
# A voter parameter file: check it with `quadvote check-config --params FILE`;
# a gateway config names it as a variable's `params` (docs/config.md).
rate_hz: 100
flagged:
  window_cycles: 10
  min_valid_cycles: 8
range:
  lower: -30.0
  upper: 45.0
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
