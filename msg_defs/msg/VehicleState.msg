# State of one vehicle at one instant, in the road frame of the scene.
# x is longitudinal (direction of travel, front bumper), y is lateral (positive to the right,
# measured from the left road edge). All values SI.
int64 id                # NGSIM Vehicle_ID; 0 when the slot is empty
bool valid              # false when the vehicle is absent at this instant (fields then NaN)
float64 x_m             # longitudinal position of the front bumper [m]
float64 y_m             # lateral position of the front centre [m]
float64 vx_mps          # longitudinal speed, from smoothed positions [m/s]
float64 vy_mps          # lateral speed, from smoothed positions [m/s]
float64 ax_mps2         # longitudinal acceleration, from smoothed positions [m/s^2]
float64 ay_mps2         # lateral acceleration, from smoothed positions [m/s^2]
float64 x_raw_m         # unsmoothed longitudinal position as logged [m]
float64 y_raw_m         # unsmoothed lateral position as logged [m]
float64 v_raw_mps       # speed as logged by NGSIM (v_Vel) [m/s]
float64 a_raw_mps2      # acceleration as logged by NGSIM (v_Acc) [m/s^2]
int32 lane              # lane number (1 = leftmost main lane; 6 aux, 7 on-ramp, 8 off-ramp)
float64 length_m        # vehicle length [m] (assumed value when the source has none)
float64 width_m         # vehicle width [m] (assumed value when the source has none)
