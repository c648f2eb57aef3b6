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
    graph_scale: 32.0
    graph_ate_m:
      '1':
      - 0.3237
      - 0.2217
      '2':
      - 0.3056
      - 0.1771
      '4':
      - 0.2512
      - 0.1453
      '8':
      - 0.2284
      - 0.1323
      '16':
      - 0.2216
      - 0.1287
      '32':
      - 0.2203
      - 0.1286
      '64':
      - 0.2203
      - 0.1292
      '128':
      - 0.2204
      - 0.1297
  robot:
    scale: 0.11572676884928178
    pairs: 1289
    sequences:
    - rb_lab_train_9
    - rb_corridor_train_8
    - rb_office_train_6
    graph_scale: 128.0
    graph_ate_m:
      '1':
      - 0.0919
      - 0.0413
      - 0.0431
      '2':
      - 0.0461
      - 0.0325
      - 0.0229
      '4':
      - 0.0291
      - 0.0321
      - 0.0136
      '8':
      - 0.0209
      - 0.0355
      - 0.01
      '16':
      - 0.0178
      - 0.0376
      - 0.0083
      '32':
      - 0.016
      - 0.0367
      - 0.0076
      '64':
      - 0.0152
      - 0.0368
      - 0.0074
      '128':
      - 0.0142
      - 0.0385
      - 0.0076
