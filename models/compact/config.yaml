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
cov_scale: 0.24372861944672333
calibration:
  handheld:
    scale: 0.28410026955173423
    pairs: 2951
    sequences:
    - hh_library_5
    - hh_corridor_4
    graph_scale: 64.0
    graph_ate_m:
      '1':
      - 0.6552
      - 0.3953
      '2':
      - 0.6533
      - 0.312
      '4':
      - 0.5559
      - 0.242
      '8':
      - 0.4865
      - 0.1911
      '16':
      - 0.4126
      - 0.1562
      '32':
      - 0.4218
      - 0.1375
      '64':
      - 0.4402
      - 0.1284
      '128':
      - 0.4545
      - 0.1256
  robot:
    scale: 0.1870061592055472
    pairs: 3867
    sequences:
    - rb_lab_train_9
    - rb_corridor_train_8
    - rb_office_train_6
    graph_scale: 128.0
    graph_ate_m:
      '1':
      - 0.1863
      - 0.1434
      - 0.082
      '2':
      - 0.1124
      - 0.0857
      - 0.0446
      '4':
      - 0.065
      - 0.0641
      - 0.0268
      '8':
      - 0.0409
      - 0.0531
      - 0.0184
      '16':
      - 0.0287
      - 0.0483
      - 0.0144
      '32':
      - 0.0227
      - 0.0495
      - 0.0123
      '64':
      - 0.0198
      - 0.0492
      - 0.011
      '128':
      - 0.0184
      - 0.0499
      - 0.0109
