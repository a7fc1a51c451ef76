# A histogram belief over one preference parameter.
string name                     # "theta_md" (object's belief about the ego) or "theta_thwf"
float64[] bin_centers           # parameter value at each bin centre [-]
float64[] bin_edges             # len(bin_centers) + 1 edges [-]
float64[] prior                 # prior probabilities, sum to 1
float64[] posterior             # posterior probabilities, sum to 1
float64 kl_nats                 # KL(posterior || prior) [nats]
float64 entropy_nats            # entropy of the posterior [nats]
