model:
  preset: compact
  variant: all_sf
  width: 128
  height: 96
  encoder:
    channels:
    - 16
    - 32
    - 64
    - 64
    - 96
    - 96
    - 128
    - 128
    - 128
    pooled_rows: 1
    pooled_cols: 2
  imu_samples: 20
  imu_hidden: 16
  regressor_hidden: 128
  regressor_layers: 2
  head_dims:
  - 64
  - 32
  dropout: 0.25
  log_sigma_min: -7.0
  log_sigma_max: 2.0
data:
  target_fps: 4.5
  cut_length: 8
  gap_factors:
  - 1.0
  thermal_norm: global
cov_scale: 0.2262119704194423
calibration:
  handheld:
    scale: 0.4123034290130822
    pairs: 983
    sequences:
    - hh_library_5
    - hh_corridor_4
  robot:
    scale: 0.11572676884928178
    pairs: 1289
    sequences:
    - rb_lab_train_9
    - rb_corridor_train_8
    - rb_office_train_6
