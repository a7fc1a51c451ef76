"""Managed (lifecycle) nodes: the planner and the belief updater as rclpy LifecycleNodes.

The standard ROS 2 state machine (lifecycle_msgs; services `<node>/change_state`, `get_state`,
... as on every managed node, so `ros2 lifecycle set /planner configure` works on a ROS install):

  unconfigured --configure--> inactive --activate--> active
  active --deactivate--> inactive --cleanup--> unconfigured;  any --shutdown--> finalized

  configure   loads and validates the weights file and the configuration, warms up, creates the
              publishers, subscriptions and timers (`configure_node`). A failure (missing or
              invalid weights: CommPlannerError) leaves the node unconfigured; the reason goes to
              the log, the status and /diagnostics (the ChangeState answer has no text field).
  activate    starts processing: input that arrives is answered and published.
  deactivate  stops publishing: input that arrives is ignored (and counted, `inactive_ignored`),
              everything the node holds (weights, beliefs, history, counters) stays.
  cleanup     frees what configure made (`cleanup_node`: publishers, subscriptions, timers,
              weights): back to unconfigured.
  shutdown    (from unconfigured, inactive or active) frees what configure made as cleanup
              does; the status and /diagnostics stay, saying 'finalized'.

A ChangeState request for a transition the current state does not have (by label or by id,
as Nav2's lifecycle manager sends them; the callback-result ids 10..62 and unknown ids included)
answers success=false and leaves the node in its state: rclpy 7.1 raises RCLError for an
unregistered transition id out of the service callback, which ends the process
(ros2/rclpy#1209), so `Managed` serves change_state through `answer_change_state`, which
answers that error with success=false.

`autostart` (parameter, default true): the node configures and activates itself at start-up and
behaves as a plain node (a configure failure stops it with the reason, exit status 2).
`comm-planner run` and launch/comm_planner.launch.py start the managed nodes with autostart
false and drive the transitions themselves. The status of a node outside `active` says which
state it is in.
"""
from __future__ import annotations

from typing import Any

from lifecycle_msgs.srv import ChangeState
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from comm_planner.errors import CommPlannerError, ConfigError
from comm_planner.nodes.common import ERROR, OK
from comm_planner.nodes.params import Param

AUTOSTART = Param('autostart', True, 'configure and activate at start-up; false = stay '
                  'unconfigured until a lifecycle manager (comm-planner run, the launch file, '
                  'ros2 lifecycle set) drives the transitions.', read_only=True)
MANAGED_NODES = ('belief_updater', 'planner')


class Managed(LifecycleNode):
    """A LifecycleNode whose transitions call the subclass's `configure_node()` (raise
    CommPlannerError to refuse) and `cleanup_node()`; `active` gates the processing. The
    subclass has `p` (ParamSet with AUTOSTART), `status` (StatusReporter) and calls `start()`
    at the end of its __init__."""

    p: Any
    status: Any
    active = False
    configured = False
    unconfigured_reason = ''

    def __init__(self, node_name: str) -> None:
        super().__init__(node_name)
        name = f'{self.get_fully_qualified_name()}/change_state'
        served = [s for s in self.services if s.srv_name == name]
        assert len(served) == 1, f'one {name} service expected, found {len(served)}'
        self.rclpy_change_state = served[0].callback
        served[0].callback = self.answer_change_state

    def answer_change_state(self, request: ChangeState.Request,
                            response: ChangeState.Response) -> ChangeState.Response:
        """The change_state service: rclpy's own handling, and success=false (with a warning)
        for a transition the current state does not have. rclpy answers an unknown label so
        itself; an unknown id raises RCLError from the state machine before anything changed
        (the state stays), which is caught here instead of ending the process."""
        try:
            return self.rclpy_change_state(request, response)
        except rclpy_implementation.RCLError as exc:
            t = request.transition
            asked = f'label {t.label!r}' if t.label else f'id {t.id}'
            self.get_logger().warning(f'change_state: transition {asked} refused, the current '
                                      f'state has no such transition ({exc}); answered '
                                      'success=false')
            response.success = False
            return response

    def configure_node(self) -> None:
        """The node's configure step (each managed node defines it)."""
        raise NotImplementedError

    def cleanup_node(self) -> None:
        """The node's cleanup step (each managed node defines it)."""
        raise NotImplementedError

    def activated(self) -> None:
        """Hook: the node became active (set its status)."""

    def start(self) -> None:
        """autostart: configure and activate now (ConfigError with the reason when configure
        fails); else wait, unconfigured, for a lifecycle manager."""
        if not self.p['autostart']:
            self.status.set(OK, 'unconfigured: waiting for configure (autostart false)')
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise ConfigError(self.unconfigured_reason)
        self.trigger_activate()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure_node()
        except CommPlannerError as exc:
            self.unconfigured_reason = str(exc)
            self.get_logger().error(f'configure failed, still unconfigured: {exc}')
            self.status.set(ERROR, f'unconfigured: configure failed: {exc}', log=False)
            self.cleanup_node()
            return TransitionCallbackReturn.FAILURE
        self.configured = True
        self.unconfigured_reason = ''
        if not self.p['autostart']:
            self.status.set(OK, 'inactive: configured, waiting for activate')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        self.activated()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.status.set(OK, 'inactive: deactivated, nothing is published (state kept)')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.configured = False
        self.cleanup_node()
        self.status.set(OK, 'unconfigured: cleaned up')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        if self.configured:   # from inactive or active: free what configure made
            self.configured = False
            self.cleanup_node()
        self.status.set(OK, 'finalized: shut down')
        return TransitionCallbackReturn.SUCCESS

    def destroy_entities(self, *entities: Any) -> None:
        """Destroy subscriptions, publishers and timers that configure created (None skipped)."""
        for e in entities:
            if e is None:
                continue
            kind = type(e).__name__
            if kind == 'Timer':
                self.destroy_timer(e)
            elif kind == 'Subscription':
                self.destroy_subscription(e)
            else:
                self.destroy_publisher(e)
