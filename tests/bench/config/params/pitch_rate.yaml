# Voter parameters for pitch rate (deg/s) at 5 Hz: the vcan bench suite's copy
# of config/params/pitch_rate.yaml.
rate_hz: 5
flagged:                  # in cycles: 2 s at 5 Hz (0.1 s at 100 Hz); left as is
  window_cycles: 10
  min_valid_cycles: 8
range:
  lower: -120.0
  upper: 120.0
  persistence_s: 0.1
miscompare:
  instant_threshold: 5.0
  persistent_on: 3.0
  persistent_off: 2.0
  filter_tau_s: 1.0
oscillation:
  band_low_rad_s: 6.0
  band_high_rad_s: 15.0   # 5 Hz: below the Nyquist limit, pi * 5 = 15.7 rad/s
  amplitude_threshold: 2.0
  window_s: 2.0
  confirm_s: 0.5
split:
  small_threshold: 0.5
  large_threshold: 5.0
  persistence_s: 0.3
consolidation:
  healing_s: 5.0
  persistence_s: 0.0
fading:
  transition_s: 0.3
reacquisition:              # not in the paper (R-D-21): optional, these are the defaults
  enabled: true             # every input validity 0 for longer than time_s: the next
  time_s: 0.1               # cycle with a valid signal starts as at power-on
