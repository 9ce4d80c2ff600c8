# The loader probes: file -> the loader it goes through and the error it must give
# (a regular expression; null: it must load). tests/test_fuzz_loaders.py replays them.
config_bom.yaml: {loader: config, error: null}
config_merge_override.yaml: {loader: config, error: null}
config_latin1.yaml:
  loader: config
  error: 'config_latin1\.yaml:1: not UTF-8 text: byte 0xe9 at column 97 \(offset 96, invalid continuation byte\); save the file as UTF-8$'
config_utf16.yaml:
  loader: config
  error: 'config_utf16\.yaml: not UTF-8 text: it is UTF-16 \(byte order mark\); save it as UTF-8$'
config_duplicate_variables.yaml:
  loader: config
  error: "config_duplicate_variables\\.yaml:\\d+: invalid YAML: duplicate key 'variables' \\(first given at line \\d+\\)$"
config_duplicate_sensor_key.yaml:
  loader: config
  error: "config_duplicate_sensor_key\\.yaml:\\d+: invalid YAML: duplicate key 'value' \\(first given at line \\d+\\)$"
config_true_and_1.yaml:
  loader: config
  error: "config_true_and_1\\.yaml:2: invalid YAML: duplicate key 'true' \\(first given as '1' at line 2\\)$"
config_newline_key.yaml:
  loader: config
  error: "config_newline_key\\.yaml: 'rate\\\\nhz': unknown key \\(got 100\\)$"
config_huge_integer.yaml:
  loader: config
  error: 'config_huge_integer\.yaml: rate_hz: must be finite \(got 1000+\.\.\.\)$'
config_deep_nesting.yaml:
  loader: config
  error: 'config_deep_nesting\.yaml:2: invalid YAML: nested more than 64 levels deep$'
params_latin1.yaml:
  loader: params
  error: 'params_latin1\.yaml:1: not UTF-8 text: byte 0xb0 at column \d+ \(offset \d+, invalid start byte\); save the file as UTF-8$'
params_duplicate_key.yaml:
  loader: params
  error: "params_duplicate_key\\.yaml:\\d+: invalid YAML: duplicate key 'upper' \\(first given at line \\d+\\)$"
params_nul_byte.yaml:
  loader: params
  error: 'params_nul_byte\.yaml:\d+: invalid YAML: unacceptable character #x0000: special characters are not allowed$'
