# comm_monitor (comm_planner/nodes/comm_monitor.py)
comm_monitor:
  ros__parameters:
    prejudice_source: plan     # plan (expected over responses) | observed (belief_updater)
    print: true                # one compact line per cycle on stdout
    publish_markers: true
    markers_frame_id: comm_planes
    max_input_age_s: 2.0       # no decision for longer while input is expected: status WARN [s]
    record_path: ''            # new MCAP bag folder to record every topic into ('' = none)
    beliefs_keep: 50
