# The level-2 persuasion planner's decision for one cycle.
std_msgs/Header header          # stamp = stamp of the scene state planned from
string pair_id
bool valid                      # false: no plan (see status); path is then empty
string status
nav_msgs/Path path              # chosen ego trajectory, 10 Hz over the horizon
float64[] path_speed_mps        # speed along the path [m/s]
uint32 n_candidates             # size of the ego lattice
uint32 chosen_index             # index of the chosen candidate in the lattice
float64 chosen_probability      # P(zeta_E | x0) of the chosen candidate
uint32[] top_indices            # most probable candidates, best first
float64[] top_probabilities     # their probabilities
float64[] top_lateral_fraction  # their lateral target (0 keep, 1 change) [-]
float64[] top_terminal_speed_mps
float64 entropy_nats            # entropy of P(zeta_E | x0) [nats]
Utilities chosen                # the four utilities of the chosen action
float64[] theta_sc              # weights used: [si, pride, inquiry, benef]
string[] feature_names          # names of the functional features, in order
float64[] functional_rewards    # theta_E * f_E per feature of the chosen action (expected)
float64 compute_time_s          # wall time of the cycle [s]
string weights_id               # identifier (sha256 prefix) of the weights file used
# What the P-I / P-P planes are computed from (core.planes.compute_planes, by comm_monitor)
float64[] candidate_pride       # R_pride of every ego candidate, lattice order [-]
float64[] candidate_inquiry     # R_inquiry of every ego candidate, lattice order [nats]
float64[] obj_prejudice_nats    # prejudice of the chosen action after each object candidate [nats]
float64 prejudice_nats          # prejudice of the plan: observed, or expected over responses [nats]
string prejudice_source         # "observed" | "expected"
# The safety gate (core/safety.py): which candidates were removed before the choice
bool gate_enabled               # false: the choice is the game's, unfiltered
uint32 n_pruned                 # ego candidates the gate removed (0 .. n_candidates)
string[] gate_rules             # names of the gate's rules, in the order of pruned_by_rule
uint32[] pruned_by_rule         # candidates failing each rule (a candidate may fail several)
bool fallback_used              # no candidate passed every rule: the fallback was executed
string fallback                 # "" | "brake" / "abort": the emergency stop (in lane / back to origin) | "least_risk": the least severe lattice candidate
float64 fallback_decel_mps2     # deceleration of the fallback's stop [m/s^2] (0: not a stop)
bool theta_sc_overridden        # theta_sc (pride / inquiry) set by planner parameters, not the file
# The choice rule (core.plan.choose, config/core.yaml planner.choice)
string choice_rule              # "hazard" | "candidate" | "manoeuvre"
float64 p_change                # the game's P(change): total probability of the lane-changing candidates [-]
float64 change_survival         # hazard: the model's probability that the human has not begun the change by now (1 otherwise) [-]
bool change_decided             # hazard: the change is decided, and stays so over the drive (otherwise: P(change) >= 1/2)
