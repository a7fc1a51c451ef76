# The interaction state of one lane-change pair at one instant (one 10 Hz log frame).
std_msgs/Header header          # stamp = log time of the frame; frame_id = "road"
string pair_id                  # e.g. "S001"
int64 frame                     # source Frame_ID
string kind                     # "mandatory" or "discretionary"
VehicleState ego                # the lane changer
VehicleState object             # the follower in the target lane at the crossing
VehicleState lead_target        # ego's leader in the target lane (FV2); valid=false if unknown
VehicleState lead_origin        # ego's leader in the origin lane (FV1); valid=false if unknown
VehicleState[] others           # any further logged vehicles near the pair
int32 origin_lane               # lane the ego leaves
int32 target_lane               # lane the ego enters
float64 origin_center_y_m       # lateral position of the origin lane centre at the ego [m]
float64 target_center_y_m       # lateral position of the target lane centre at the ego [m]
float64 lane_width_m            # lane width [m]
float64 origin_lane_end_x_m     # x where the origin lane ends [m]; +inf for a through lane
float64 target_lane_end_x_m     # x where the target lane ends [m]; +inf for a through lane
