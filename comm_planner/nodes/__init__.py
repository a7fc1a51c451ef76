"""The ROS 2 nodes of comm_planner (one module per node, each with `main()`).

A node that `comm-planner run` started (nodes/runner.py sets $COMM_PLANNER_RUNNER_PID to its own
pid) spends seconds importing rclpy and torch before `common.run_node` installs its stop
handlers; a stop signal in that time ends it quietly with 128 + the signal instead of a
KeyboardInterrupt traceback in the runner's output.
"""
import os as _os

if _os.environ.get('COMM_PLANNER_RUNNER_PID', '') == str(_os.getppid()):
    import signal as _signal

    def _quiet_exit(signum: int, _frame: object) -> None:
        _os._exit(128 + signum)

    for _sig in (_signal.SIGINT, _signal.SIGTERM):
        _signal.signal(_sig, _quiet_exit)
