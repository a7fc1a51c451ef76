# comm_planner weights file (format: docs/calibration.md)
format: comm_planner.weights/1
model: cmirl
description: 'C-MIRL calibrated on the shipped sample bags/ (6 discretionary US-101 pairs, pooled train
  scenes) under the channel reading s30_raw, every stage to its optimality test; rebuild: see docs/calibration.md'
theta_e: {speed: 0.8350254597315929, accel_x: -0.5297761571339512, accel_y: -1.9195145322526104, jerk: -1.3522387023944153,
  thwf_risk: -0.01, thwb_risk: 0.4528593139087862, collision: -10.0, social_impact: -0.9132773624331367,
  md: 0.4025625482095651}
theta_o: {speed: 2.882767845672702, accel_x: -0.8040823659355647, accel_y: -1.6859588642327517, jerk: -1.831088220675869,
  thwf_risk: -0.01, thwb_risk: 0.0011134537182067238, collision: -10.0, social_impact: -0.01, md: 0.0}
theta_sc: {si: 1.1620020205479817, pride: 0.16570079852786423, inquiry: -0.3814653860231735, benef: -0.05411045457663666}
scales: {speed: 351.37534382993414, accel_x: 22.37704205136875, accel_y: 13.486257974366783, jerk: 25.885709196586355,
  thwf_risk: 3.6071908920204265, thwb_risk: 1.663929722261315, collision: 0.44625396825396824, social_impact: 2.022330269743803,
  md: 0.08558894711259961}
game: {prior: bimodal, use_si: true, use_pride: true, use_inquiry: true, use_benef: true, expression_affordance: true,
  listening_affordance: true, inquiry_mode: mi, sigma_next: 30.0, feature_scales: dataset, thwf_feature: raw,
  virtual_mix: headway, missing_leader: cap, next_move: gaussian, next_md_weight: belief}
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
  command: 'comm-planner calibrate bags --out config/default_weights.yaml --model cmirl --workers 1 --description
    ''C-MIRL calibrated on the shipped sample bags/ (6 discretionary US-101 pairs, pooled train scenes)
    under the channel reading s30_raw, every stage to its optimality test; rebuild: see docs/calibration.md'''
  scenes:
    train: 210
    test: 90
    dropped: []
  settings: {iterations: 500, sc_iterations: 500, joint_iterations: 0, lr: 0.05, l2: 0.01, rel_tol: 1.0e-09,
    patience: 10, min_train_scenes: 3, init_scale: 0.1, optimizer: lbfgs, gtol: 1.0e-06}
  feature_variant: all
log:
  stages:
  - stage: mirl
    optimizer: lbfgs
    iterations: 32
    evaluations: 34
    stopped: converged
    converged: true
    grad_norm: 9.013802498e-07
    rel_change: 4.922654436e-12
    gtol: 1.0e-06
    rel_tol: 1.0e-09
    best_iteration: 32
    seconds: 93.5384
    train_scenes: 210
    ll_start: -8.022680129
    ll_best: -5.964532947
    trace:
      iteration: [0, 10, 20, 30, 32]
      objective: [-8.024146629, -6.08234476, -6.078756904, -6.078756802, -6.078756802]
      ll_ego: [-3.813817662, -2.61474528, -2.611708353, -2.611732424, -2.611732409]
      ll_obj: [-4.208862467, -3.366440559, -3.352821999, -3.352800675, -3.352800538]
  - stage: cmirl_sc
    optimizer: lbfgs
    iterations: 20
    evaluations: 23
    stopped: converged
    converged: true
    grad_norm: 7.547961308e-07
    rel_change: 3.589920027e-12
    gtol: 1.0e-06
    rel_tol: 1.0e-09
    best_iteration: 20
    seconds: 0.1526
    train_scenes: 210
    ll_start: -5.964532947
    ll_best: -5.943979437
    trace:
      iteration: [0, 10, 20]
      objective: [-5.964532947, -5.945796911, -5.944990163]
      ll_ego: [-2.611732409, -2.592714906, -2.5911789]
      ll_obj: [-3.352800538, -3.352800538, -3.352800538]
  mirl_train_ll: -5.964532946810092
  train_ll: -5.943979437346149
  evaluation:
    train: {fde3: 1.1056590447535755, fde1: 1.7370644600392608, h: 2.5911788995687717, h_obj: 3.3528005377773766,
      n: 210}
    test: {fde3: 1.0682642342077684, fde1: 1.6535921744088447, h: 2.6197064814149824, h_obj: 3.5239841249757275,
      n: 90}
  seconds: 109.93
