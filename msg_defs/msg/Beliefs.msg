# The two beliefs of the communicative game, updated from observed motion.
std_msgs/Header header          # stamp = stamp of the scene state they were computed from
string pair_id
bool valid                      # false when computed from invalid or stale input
string status                   # human-readable reason when valid is false
Belief theta_md                 # object's belief over the ego's mandatory-LC preference
Belief theta_thwf               # ego's belief over the object's headway preference
float64 prejudice_nats          # KL(theta_thwf posterior || prior), eq. preju / obj_clar [nats]
