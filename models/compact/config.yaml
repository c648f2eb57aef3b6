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
  imu_skip: true
data:
  target_fps: 15.0
  cut_length: 8
  gap_factors:
  - 1.0
  thermal_norm: highpass
cov_scale: 0.21411271273246224
calibration:
  handheld:
    scale: 0.27953308557432377
    pairs: 2951
    sequences:
    - hh_library_5
    - hh_corridor_4
    graph_scale: 32.0
    graph_ate_m:
      '1':
      - 0.5313
      - 0.3834
      '2':
      - 0.4551
      - 0.2869
      '4':
      - 0.3357
      - 0.2011
      '8':
      - 0.2408
      - 0.1413
      '16':
      - 0.1928
      - 0.1115
      '32':
      - 0.1895
      - 0.1033
      '64':
      - 0.2053
      - 0.104
      '128':
      - 0.2211
      - 0.1067
  robot:
    scale: 0.14839612499580793
    pairs: 3867
    sequences:
    - rb_lab_train_9
    - rb_corridor_train_8
    - rb_office_train_6
    graph_scale: 64.0
    graph_ate_m:
      '1':
      - 0.0578
      - 0.0826
      - 0.0369
      '2':
      - 0.0299
      - 0.0448
      - 0.0214
      '4':
      - 0.0192
      - 0.041
      - 0.0142
      '8':
      - 0.0153
      - 0.0433
      - 0.0113
      '16':
      - 0.0141
      - 0.0434
      - 0.0111
      '32':
      - 0.0137
      - 0.0479
      - 0.0103
      '64':
      - 0.0135
      - 0.0503
      - 0.01
      '128':
      - 0.0131
      - 0.0498
      - 0.0104
