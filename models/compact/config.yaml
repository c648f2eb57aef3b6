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
cov_scale: 0.2262119704194423
