# Voter parameters for calibrated airspeed (kt) at 5 Hz: the vcan bench suite's copy
# of config/params/airspeed.yaml.
rate_hz: 5
flagged:                  # in cycles: 2 s at 5 Hz (0.1 s at 100 Hz); left as is
  window_cycles: 10
  min_valid_cycles: 8
range:
  lower: 30.0
  upper: 450.0
  persistence_s: 0.3
miscompare:
  instant_threshold: 10.0
  persistent_on: 6.0
  persistent_off: 4.0
  filter_tau_s: 3.0
oscillation:
  band_low_rad_s: 4.0
  band_high_rad_s: 15.0   # 5 Hz: below the Nyquist limit, pi * 5 = 15.7 rad/s
  amplitude_threshold: 5.0
  window_s: 2.0
  confirm_s: 1.0
split:
  small_threshold: 2.0
  large_threshold: 10.0
  persistence_s: 0.5
consolidation:
  healing_s: 10.0
  persistence_s: 0.0
fading:
  transition_s: 1.0
reacquisition:              # not in the paper (R-D-21): optional, these are the defaults
  enabled: true             # every input validity 0 for longer than time_s: the next
  time_s: 0.1               # cycle with a valid signal starts as at power-on
