# Pride-Inquiry (P-I) and Pride-Prejudice (P-P) plane values (paper section 3-4 "planes").
std_msgs/Header header          # stamp = stamp of the scene state the values come from
string pair_id
bool valid
float64 pride                   # pride of the chosen action [-]
float64 inquiry                 # inquiry of the chosen action [nats]
float64 prejudice               # prejudice (ego posterior over theta_thwf vs prior) [nats]
float64 pride_min               # bounds over all ego candidates
float64 pride_max
float64 inquiry_min
float64 inquiry_max
float64 prejudice_min           # bounds over all object candidates
float64 prejudice_max
float64 pi_tendency             # P-I: (pride_n - inquiry_n)/sqrt(2); + expression, - elicitation
float64 pi_intensity            # P-I: (pride_n + inquiry_n)/sqrt(2); engaged vs inattentive
float64 pp_tendency             # P-P: (pride_n - prejudice_n)/sqrt(2); + directive, - compliance
float64 pp_intensity            # P-P: (pride_n + prejudice_n)/sqrt(2); alignment / engagement
