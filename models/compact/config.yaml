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
  imu_skip_gate_rotation: true
data:
  target_fps: 15.0
  cut_length: 8
  gap_factors:
  - 1.0
  thermal_norm: highpass
cov_scale: 0.24372861944672333
calibration:
  handheld:
    scale: 1.0434681273411934
    pairs: 2951
    sequences:
    - hh_library_5
    - hh_corridor_4
    graph_scale: 128.0
    graph_ate_m:
      '1':
      - 0.491
      - 0.2297
      '2':
      - 0.3849
      - 0.1598
      '4':
      - 0.3361
      - 0.1137
      '8':
      - 0.2878
      - 0.0965
      '16':
      - 0.271
      - 0.0959
      '32':
      - 0.2425
      - 0.0937
      '64':
      - 0.2225
      - 0.0917
      '128':
      - 0.2143
      - 0.0947
    criterion: goals
    axis_sigma:
    - 0.25383725984404903
    - 0.20343234826331802
    - 0.2100331993735261
    - 0.47239588440325836
    - 1.0130024308636416
    - 0.5543008684261405
  robot:
    scale: 1.1278383541187815
    pairs: 3867
    sequences:
    - rb_lab_train_9
    - rb_corridor_train_8
    - rb_office_train_6
    graph_scale: 128.0
    graph_ate_m:
      '1':
      - 0.0769
      - 0.2264
      - 0.078
      '2':
      - 0.0479
      - 0.1343
      - 0.0371
      '4':
      - 0.0323
      - 0.0873
      - 0.0191
      '8':
      - 0.0243
      - 0.066
      - 0.0117
      '16':
      - 0.0203
      - 0.0578
      - 0.0099
      '32':
      - 0.0179
      - 0.0543
      - 0.0098
      '64':
      - 0.0162
      - 0.053
      - 0.0101
      '128':
      - 0.0148
      - 0.0523
      - 0.0103
    criterion: goals
    axis_sigma:
    - 0.20222841647134887
    - 0.12805622519663878
    - 0.20075819891627564
    - 0.9679989937506913
    - 0.37613149121529216
    - 0.061349833869385924
