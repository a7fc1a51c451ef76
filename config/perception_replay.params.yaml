# perception_replay (comm_planner/nodes/perception_replay.py). Use with
#   perception_replay --ros-args --params-file config/perception_replay.params.yaml
# Floats need a decimal point (1.0, not 1): ROS parameters are strictly typed.
perception_replay:
  ros__parameters:
    bag: bags                  # a pair bag folder, or a folder of them (read-only)
    pairs: ['']                # pair ids (folder names) to play; [''] = all
    rate: 1.0                  # x the log rate (10 Hz log -> 10 Hz at 1.0)
    as_fast_as_planner: false  # next frame as soon as the planner answered the last one
    planner_timeout_s: 20.0    # as_fast_as_planner: give up waiting after this [s]
    loop: false
    paused: false
    publish_clock: true        # /clock with the log stamps (other nodes: use_sim_time)
    wait_for_subscribers: 0    # wait for this many scene_state subscribers before playing
    wait_timeout_s: 10.0
    exit_at_end: true          # end the node after the last frame (unless loop)
