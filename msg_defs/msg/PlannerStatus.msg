# Health of a node of the suite, published whenever its state changes and once per second.
uint8 OK=0
uint8 WARN=1
uint8 ERROR=2
std_msgs/Header header
string node                     # name of the reporting node
uint8 level
string message                  # what is wrong and what to do
bool plan_published             # planner: whether this cycle published a plan
float64 input_age_s             # age of the newest input at the time of the report [s]
