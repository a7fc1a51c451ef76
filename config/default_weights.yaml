# comm_planner weights file (format: docs/calibration.md)
format: comm_planner.weights/1
model: cmirl
description: 'C-MIRL calibrated on the shipped sample bags/ (6 discretionary US-101 pairs, pooled train
  scenes); rebuild: see docs/calibration.md'
theta_e: {speed: 1.276925669870816, accel_x: -0.864919704624666, accel_y: -1.3332523438335286, jerk: -1.1342468549787037,
  thwf_risk: -0.01, thwb_risk: 0.5861294489771595, collision: -10.0, social_impact: -0.7524401543871295,
  md: 0.18490775577420715}
theta_o: {speed: 1.58084713499892, accel_x: -1.2431736359198966, accel_y: -1.609893991093831, jerk: -1.3271663056655725,
  thwf_risk: -0.011843170007243671, thwb_risk: 0.00447629357757839, collision: -10.0, social_impact: -0.01,
  md: 0.0}
theta_sc: {si: 1.2364213736761158, pride: 0.07170309116121246, inquiry: 0.05498348132335614, benef: 0.33576054872964045}
scales: {speed: 351.37534382993414, accel_x: 22.37704205136875, accel_y: 13.486257974366783, jerk: 25.885709196586355,
  thwf_risk: 3.6071908920204265, thwb_risk: 1.663929722261315, collision: 0.44625396825396824, social_impact: 2.022330269743803,
  md: 0.08558894711259961}
game: {prior: bimodal, use_si: true, use_pride: true, use_inquiry: true, use_benef: true, expression_affordance: true,
  listening_affordance: true, inquiry_mode: mi, sigma_next: 1.0}
lattice:
  horizon_s: 3.0
  dt_s: 0.1
  ego_lateral_fractions: [0.0, 0.25, 0.5, 0.75, 1.0]
  ego_speed_offsets_mps: [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0]
  obj_lateral_offsets_m: [-0.3, 0.0, 0.3]
  obj_lateral_reference: start
  obj_speed_offsets_mps: [-5.0, -4.2, -3.4, -2.6, -1.8, -1.0, -0.2, 0.6, 1.4, 2.2, 3.0]
  next_lateral_fractions: [0.0, 0.5, 1.0]
  next_speed_offsets_mps: [-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
  min_speed_mps: 0.0
features: {thw_cap_s: 10.0, speed_floor_mps: 0.1, collision_margin_long_m: 0.5, collision_margin_lat_m: 0.2,
  leader_width_m: 1.9, social_gap_min_m: 2.0, obj_lead_switch: 0.5, tau0_s: 1.0, s_thw_s: 0.3, d0_m: 2.0,
  s_d_m: 2.0, v_desired_mps: 20.0, l_ref_m: 200.0}
provenance:
  bags: [bags/S001, bags/S002, bags/S008, bags/S019, bags/S022, bags/S023]
  pairs: [S001, S002, S008, S019, S022, S023]
  split:
    S001:
      kind: discretionary
      train: [2, 3, 4, 5, 6, 8, 9, 10, 13, 14, 15, 19, 20, 22, 23, 24, 25, 27, 30, 31, 32, 33, 36, 37,
        38, 39, 40, 41, 42, 43, 44, 45, 47, 48, 49]
      test: [0, 1, 7, 11, 12, 16, 17, 18, 21, 26, 28, 29, 34, 35, 46]
    S002:
      kind: discretionary
      train: [1, 2, 4, 6, 7, 9, 10, 11, 13, 14, 15, 18, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 31, 33,
        34, 35, 38, 39, 40, 41, 42, 43, 44, 48, 49]
      test: [0, 3, 5, 8, 12, 16, 17, 19, 30, 32, 36, 37, 45, 46, 47]
    S008:
      kind: discretionary
      train: [0, 1, 2, 3, 4, 5, 6, 10, 11, 12, 13, 17, 20, 21, 22, 23, 25, 26, 27, 28, 29, 30, 32, 33,
        34, 36, 37, 38, 40, 42, 44, 45, 46, 48, 49]
      test: [7, 8, 9, 14, 15, 16, 18, 19, 24, 31, 35, 39, 41, 43, 47]
    S019:
      kind: discretionary
      train: [0, 3, 4, 5, 6, 8, 9, 11, 12, 13, 14, 15, 16, 17, 19, 21, 22, 23, 26, 28, 29, 30, 31, 32,
        33, 34, 37, 38, 40, 41, 42, 43, 45, 48, 49]
      test: [1, 2, 7, 10, 18, 20, 24, 25, 27, 35, 36, 39, 44, 46, 47]
    S022:
      kind: discretionary
      train: [0, 2, 4, 5, 6, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 20, 21, 22, 23, 24, 25, 30, 31, 32,
        33, 35, 36, 37, 39, 40, 43, 45, 46, 47, 48]
      test: [1, 3, 7, 8, 19, 26, 27, 28, 29, 34, 38, 41, 42, 44, 49]
    S023:
      kind: discretionary
      train: [0, 1, 2, 4, 5, 6, 8, 9, 10, 13, 14, 15, 16, 17, 20, 21, 23, 25, 27, 28, 29, 30, 31, 32,
        34, 35, 36, 37, 39, 40, 41, 45, 46, 47, 49]
      test: [3, 7, 11, 12, 18, 19, 22, 24, 26, 33, 38, 42, 43, 44, 48]
  seed: 0
  command: 'comm-planner calibrate bags --out config/default_weights.yaml --model cmirl --iterations
    40 --description ''C-MIRL calibrated on the shipped sample bags/ (6 discretionary US-101 pairs, pooled
    train scenes); rebuild: see docs/calibration.md'''
  scenes:
    train: 210
    test: 90
    dropped: []
  settings: {iterations: 40, sc_iterations: 500, joint_iterations: 0, lr: 0.05, l2: 0.01, rel_tol: 1.0e-06,
    patience: 10, min_train_scenes: 3, init_scale: 0.1}
  feature_variant: all
log:
  stages:
  - stage: mirl
    iterations: 40
    stopped: max_iterations
    best_iteration: 40
    seconds: 100.612
    train_scenes: 210
    ll_start: -7.846244734
    ll_best: -5.881727717
    trace:
      iteration: [0, 10, 20, 30, 40]
      objective: [-7.857711234, -6.575140009, -6.1835852, -6.011415231, -5.956113626]
      ll_ego: [-3.779998073, -3.034479207, -2.816615261, -2.694966104, -2.647531286]
      ll_obj: [-4.06624666, -3.524442413, -3.330646919, -3.257864964, -3.23419643]
  - stage: cmirl_sc
    iterations: 71
    stopped: tolerance
    best_iteration: 63
    seconds: 0.05
    train_scenes: 210
    ll_start: -5.881727717
    ll_best: -5.854434544
    trace:
      iteration: [0, 10, 20, 30, 40, 50, 60, 63, 70, 71]
      objective: [-5.881727717, -5.858614547, -5.85564477, -5.855726992, -5.855414747, -5.855328602,
        -5.85533128, -5.855318518, -5.855326834, -5.855323572]
      ll_ego: [-2.647531286, -2.6229094, -2.620434075, -2.62088205, -2.620216711, -2.620263306, -2.620288712,
        -2.620238113, -2.620221813, -2.6202233]
      ll_obj: [-3.23419643, -3.23419643, -3.23419643, -3.23419643, -3.23419643, -3.23419643, -3.23419643,
        -3.23419643, -3.23419643, -3.23419643]
  mirl_train_ll: -5.8817277169725095
  train_ll: -5.854434543899696
  evaluation:
    train: {fde3: 1.1206049631687343, fde1: 1.773955206699014, h: 2.6202381134100072, h_obj: 3.234196430489688,
      n: 210}
    test: {fde3: 1.0893541217934306, fde1: 1.6767074957714723, h: 2.627179444332841, h_obj: 3.4605345286318827,
      n: 90}
  seconds: 127.44
