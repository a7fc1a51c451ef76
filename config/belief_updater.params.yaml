# belief_updater (comm_planner/nodes/belief_updater.py)
belief_updater:
  ros__parameters:
    weights_path: ''           # '' = config/default_weights.yaml; changeable while unconfigured (lifecycle cleanup, configure)
    mode: per_scene            # per_scene (paper) | recursive
    forgetting: 0.1            # recursive: p_next ∝ post^(1-f) p0^f
    max_input_age_s: 0.35      # older scene states are stale; none for longer: status WARN [s]
    future_tolerance_s: 0.5    # stamps further ahead of the clock are rejected [s]
    stamp_check: clock         # clock (sim time / live stamps) | receipt
    window_tolerance_s: 0.02   # stamp tolerance when assembling the observed 3 s window [s]
