"""comm_planner: mutually communicative lane-change planning (MA-IRL-SC paper) for ROS 2."""

__version__ = '0.1.0'
