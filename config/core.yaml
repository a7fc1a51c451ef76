# comm_planner core defaults (docs/design.md "Core contract"). Each section mirrors one frozen
# dataclass; loading with comm_planner.config.from_mapping rejects unknown keys. The values
# below equal the dataclass defaults (test/test_lattice.py and test/test_features.py check it).

# --- lattice: comm_planner.core.lattice.LatticeConfig (owner: lattice & features) -------------
# Candidates are polynomials over the horizon: quintic lateral to (y_T, 0, 0), quartic
# longitudinal to (v_T, a = 0) (Frenet lattice of Huang et al., paper section 3-methods).
# Sizes follow the paper: 5 x 7 = 35 ego, 3 x 11 = 33 object, 3 x 11 = 33 next-horizon.
lattice:
  horizon_s: 3.0              # T [s]; horizon_s / dt_s + 1 = 31 samples
  dt_s: 0.1                   # sample period [s] (the 10 Hz of the logs)
  # ego lateral targets as fractions of the lane change: 0 = origin-lane centre (LK),
  # partial = lane anticipation (LA), 1 = target-lane centre (LC)
  ego_lateral_fractions: [0.0, 0.25, 0.5, 0.75, 1.0]
  # partial fractions (0 < f < 1) of: origin = the whole lane change | current = what remains of
  # it from the ego's lateral progress at t0 (a partial target is then always a move onwards)
  ego_lateral_reference: origin
  ego_speed_offsets_mps: [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0]   # v_T = v0 + offset [m/s]
  obj_lateral_offsets_m: [-0.3, 0.0, 0.3]   # object lateral targets: reference + offset [m]
  obj_lateral_reference: start              # start (its y0) | lane_centre (target centre)
  obj_speed_offsets_mps: [-5.0, -4.2, -3.4, -2.6, -1.8, -1.0, -0.2, 0.6, 1.4, 2.2, 3.0]
  # ego next horizon (sec 3-2), from each ego candidate's end state; must hold 0 (LK) and 1 (LC);
  # the midway targets are sampled but enter no feature
  next_lateral_fractions: [0.0, 0.5, 1.0]
  next_speed_offsets_mps: [-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
  min_speed_mps: 0.0          # terminal speeds are clipped at this (duplicates are kept) [m/s]

# --- features: comm_planner.core.features.FeatureConfig (owner: lattice & features) -----------
features:
  thw_cap_s: 10.0               # THW = gap / v_follower clipped to [0, cap]; no vehicle -> cap
  speed_floor_mps: 0.1          # follower speed floor in the THW division [m/s]
  collision_margin_long_m: 0.5  # bounding boxes overlap: |dx| < (L1 + L2) / 2 + margin [m]
  collision_margin_lat_m: 0.2   #                        |dy| < (W1 + W2) / 2 + margin [m]
  leader_width_m: 1.9           # width of the leaders FV1 / FV2 (not in the scene arrays) [m]
  social_gap_min_m: 2.0         # gap floor of the braking max(0, dv)^2 / (2 max(gap, g)) [m]
  obj_lead_switch: 0.5          # lateral progress w_t above which the ego is in the target lane
  tau0_s: 1.0                   # C_CF = sig((THWB_T - tau0)/s) sig((THWF_T - tau0)/s) [s]
  s_thw_s: 0.3                  #   logistic scale s [s]
  d0_m: 2.0                     # C_LC = w_T sig((x_E - L_E - x_O - d0) / s_d) [m]
  s_d_m: 2.0                    #   logistic scale s_d [m]
  v_desired_mps: 20.0           # v0 of C_IF = min(1, v_LK / v_LC), v_LC = min(v0, v_FV2) [m/s]
  l_ref_m: 200.0                # md urgency u = clip(1 - (L_C - x_E(T)) / L_ref, 0, 1) [m];
                                # through lane: L_C = x_E(0) + L_ref

# --- game: comm_planner.core.game.GameConfig (owner: game) -----------------------------------
# The weight-dependent level-2 game (paper 3-1 .. 3-4); docs/core.md lists the equations.
game:
  md_bins: {lo: 0.0, hi: 9.0, n: 6}       # theta_md histogram: 6 equal bins over [0, 9] (5-1)
  thwf_bins: {lo: -4.0, hi: 0.0, n: 4}    # theta_THWF histogram: 4 equal bins over [-4, 0] (5-1)
  # Priors over the bin centres (core/priors.py): uniform | normal | bimodal | beta | custom.
  # Shape parameters live on the unit interval of the bin range, defaults:
  #   normal {mean: 0.5, std: 0.25}; bimodal {mode_lo: 0.2, mode_hi: 0.8, mode_std: 0.15,
  #   weight_hi: 0.5}; beta {a: 2.0, b: 5.0}; custom {probs: [one per bin]}.
  # The paper uses uniform for mandatory and bimodal for discretionary lane changes (5-5).
  prior_md: {name: uniform}
  prior_thwf: {name: uniform}
  use_si: true                  # R_SI, self-interest (ego functional reward, expected)
  use_pride: true               # R_pride, eq:sc pride
  use_inquiry: true             # R_inquiry, eq:sc inqui
  use_benef: true               # R_benef, beneficence (object functional reward, expected)
  expression_affordance: true   # factor e^{E[C_EX]} of pride (off: 1)
  listening_affordance: true    # factor e^{E[C_LI]} of inquiry (off: 1)
  inquiry_mode: mi              # mi (eq:sc info-inqui) | minkl (adjacent bins) | maxkl (pairs)
  # --- the channel readings (docs/core.md "Channel readings"; core/readings.py): each point where
  # paper 3-1 / 3-2 leaves the listening channel open. A weights file carries the reading it was
  # calibrated under (a file without these keys: the legacy reading, the first value of each).
  # Default: reading s30_raw (sigma_next 30, thwf_feature raw), chosen by the pre-registered
  # criterion of docs/results/readings_preregistration.md (results: docs/results/readings.md).
  sigma_next: 30.0              # scale of the next-move prediction: the Gaussian's std, or the
                                # divisor of the linear difference (where the bins meet next_*)
  next_move: gaussian           # gaussian: p_LC = Phi(d / sigma) | linear: clip((1 + d/sigma)/2)
  next_md_weight: belief        # d's md term weighted by the belief bin theta_md | own theta_E[md]
  virtual_mix: headway          # headway: e^-((1-p) THW + p THW') | risk: (1-p) e^-THW + p e^-THW'
  missing_leader: cap           # cap: no real leader = THW at the cap | none: no leader term
  thwf_feature: raw             # theta_THWF multiplies vf / scale[thwf_risk] | raw: vf itself
  feature_scales: dataset       # dataset: mean |f| over the calibration set | scene: per scene

# --- safety: comm_planner.core.safety.SafetyConfig (owner: planner) --------------------------
# The safety gate of the planner, the closed loop, plan-scene and diagnose-channel (never of
# calibration or evaluation, which model humans): the executed candidate is the most probable
# one that passes every rule (docs/core.md "The safety gate"); none safe: the least severe of
# the lattice and an emergency stop in the ego's lane (or the abort of a started lane change).
# Not part of a weights file.
safety:
  enabled: true
  response_time_s: 0.5          # rho, RSS response time of the ego (Shalev-Shwartz et al. 2017) [s]
  ego_brake_mps2: 8.0           # braking the ego commits to after rho (RSS a_min,brake): the
                                # fallback's emergency stop; as hard as any other car can [m/s^2]
  other_brake_max_mps2: 8.0     # worst-case deceleration of another vehicle (RSS a_max,brake) [m/s^2]
  stop_decels_mps2: [2.0, 4.0, 6.0]   # gentler fallback stops, tried before the one at
                                      # ego_brake_mps2 (the gentlest of the least severe wins)
  b_safe_mps2: 4.0              # MOBIL safety criterion (Kesting et al. 2007): max deceleration
                                # imposed on the new follower [m/s^2]
  long_margin_m: 0.5            # footprint clearance, longitudinal [m]
  lat_margin_m: 0.2             # footprint clearance, lateral [m]
  obj_min_prob: 0.001           # object responses with P(zeta_O | zeta_E) below this are ignored
  leader_width_m: 1.9           # width of the leaders FV1 / FV2 [m]
  follower_model: acc           # idm | acc: the new follower's response for b_safe (the ACC
                                # model of Kesting et al. 2010 does not over-react to a cut-in;
                                # it predicts the NGSIM followers' responses, the IDM does not:
                                # scripts/follower_response.py); idm for IDM-driven traffic
  follower_idm:                 # the new follower's IDM (Treiber et al. 2000, Table I)
    v0_mps: 33.333333333333336
    t_headway_s: 1.6
    s0_m: 2.0
    a_max_mps2: 0.73
    b_comf_mps2: 1.67
    delta: 4.0
    b_max_mps2: 9.0

planner:
  choice: hazard                # which candidate is executed (core.plan.choose): hazard = the
                                # manoeuvre rule until the change is decided at the model's median
                                # decision time, then the change (TacticalState); candidate = the
                                # most probable one; manoeuvre = the most probable one of the more
                                # probable manoeuvre (lane keeping vs changing, by total probability)
  hazard_period_s: null         # hazard: the period of the model's choice [s]; null = the
                                # lattice horizon (lattice.horizon_s)
  change_min_fraction: 0.0      # hazard: a candidate is a lane change when its lateral fraction
                                # is above this (0 = any lateral move)
