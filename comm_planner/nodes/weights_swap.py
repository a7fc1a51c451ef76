"""Weights swapped live: the planner's `weights_path` updated at runtime (SetParameters).

    ros2 param set /planner weights_path /path/to/new.weights.yaml      # on a ROS install
    comm-planner set-weights /path/to/new.weights.yaml                  # anywhere

The update is served by the parameter services: with the planner's `parameter_thread` in another
executor thread than the planning (its subscriptions and cycle timer share one mutually exclusive
callback group, the parameter services are in the node's default group), by default between two
planning callbacks of the one executor thread. There `WeightsSwap.prepare` loads the file
(io.weights validation), checks that the belief updater's beliefs still fit it (the same theta_md /
theta_THWF bins as the weights in use) and plans one synthetic scene with it
(nodes.convert.warm_up). A file that fails is refused: the reason is the parameter result, and goes
to the status and to /diagnostics (`weights_refused`); the weights in use stay. A good file waits
as the pending model; the planning thread takes it at the next cycle boundary (`take`, before a new
scene state is handled or at the cycle timer, never during a plan), so every decision is planned
with one weights file, and the Decision's weights_id says which. The swap, the new file's digest
and the cycle from which it plans are logged and published (status message, /diagnostics
`weights_since_cycle`, `weights_swaps`).
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from comm_planner.errors import CommPlannerError
from comm_planner.nodes import convert
from comm_planner.nodes import planner_model


class WeightsSwap:
    """The pending weights of a live update and the record of swaps (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: Any = None      # planner_model.Model waiting for the next cycle boundary
        self.swaps = 0
        self.since_cycle = 1           # first cycle (1-based) planned with the weights in use
        self.refused = ''              # why the last update was refused ('' = none was)

    def prepare(self, path: str, current: Any,
                load: Callable[[str], Any] | None = None) -> str | None:
        """Load and validate `path` ('' = the shipped weights) against the model in use;
        the reason when it is unusable (the update is then refused), else None (pending).
        load: how the node loads a weights file (default
        planner_model.load_planner_model)."""
        try:
            model = (load(path) if load is not None
                     else planner_model.load_planner_model(path or None))
            reason = compatibility(model, current)
            if not reason:
                convert.warm_up(model)   # plans a synthetic scene: the file is usable
        except (CommPlannerError, AssertionError, ValueError, RuntimeError, OSError) as exc:
            reason = str(exc)
        if reason:
            self.refused = f'weights_path {path!r} refused: {reason}'
            return self.refused
        with self._lock:
            self._pending = model
        return None

    def take(self) -> Any:
        """The pending model (once), or None: called by the planning thread at a boundary."""
        with self._lock:
            model, self._pending = self._pending, None
        return model

    def record(self, cycle: int) -> None:
        self.swaps += 1
        self.since_cycle = cycle
        self.refused = ''

    def values(self) -> dict[str, Any]:
        """Key values on /diagnostics."""
        return {'weights_swaps': self.swaps, 'weights_since_cycle': self.since_cycle,
                'weights_refused': self.refused}


def compatibility(new: Any, current: Any) -> str:
    """Why `new` cannot replace `current` in a running suite ('' = it can): the belief updater
    keeps its own weights, and its beliefs must have the bins of the planner's game."""
    for name in ('md_centers', 'thwf_centers'):
        a, b = getattr(new.game, name), getattr(current.game, name)
        if len(a) != len(b) or any(abs(float(x) - float(y)) > 1e-12 for x, y in zip(a, b)):
            return (f'its {name} bins differ from those in use (the belief updater publishes '
                    'beliefs over the old bins); restart the suite with the new file instead')
    return ''
