# planner (comm_planner/nodes/planner.py)
planner:
  ros__parameters:
    weights_path: ''           # '' = config/default_weights.yaml; checked at start, live updates swapped in (set-weights)
    rate_hz: 10.0              # planning cycle (stale-input watch, re-planning) (read-only)
    plan_on_arrival: true      # plan each new scene state at once (lowest latency)
    max_input_age_s: 0.35      # older input is stale: no plan [s]
    future_tolerance_s: 0.5    # stamps further ahead of the clock are rejected [s]
    stamp_check: clock         # clock (sim time / live stamps) | receipt
    require_beliefs: true      # plan only with fresh beliefs
    beliefs_wait_s: 0.2        # a state waits this long for its first beliefs (start-up, new pair, loop) [s]
    use_belief_priors: true    # plan with the priors the beliefs carry (recursive mode)
    top_k: 5
    publish_markers: true
    markers_every: 5           # markers with every 5th plan (2 Hz at 10 Hz planning)
    frame_id: road
    safety_gate: true          # execute only candidates that pass the safety gate (read-only)
    override_theta_pride: false   # true: theta_pride below instead of the weights file's (read-only)
    theta_pride: 0.0
    override_theta_inquiry: false # true: theta_inquiry below instead of the weights file's (read-only)
    theta_inquiry: 0.0
