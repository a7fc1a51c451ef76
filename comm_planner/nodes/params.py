"""Parameter helpers of the node suite: declared parameters with descriptors, validated updates.

Each node lists its parameters as `Param` specs (name, default, description, range or choices,
read_only when a restart is needed). `ParamSet.declare(node, specs)` declares them all with
ROS 2 descriptors (so `ros2 param describe` shows the description and the range on a real
install), validates the values given at start-up (`--ros-args -p` / `--params-file`), and
installs a set-parameters callback that rejects an invalid update with the reason
(range, choice, type, read-only, or a node-specific check). A node's `before_change` hook sees
an update that passed those checks and may still refuse it with a reason (the planner loads and
validates a new weights file there). Accepted updates are applied to `ParamSet.values` and
reported to the node's `on_change` hook.

Also here: `Throttle`, the keyed log throttle used for per-message warnings (each distinct
reason is logged at most once per period, so a bad stream cannot flood the log).
"""
from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.node import Node
from rclpy.parameter import Parameter

from comm_planner.errors import ConfigError

Check = Callable[[Any, dict[str, Any]], 'str | None']


@dataclass(frozen=True)
class Param:
    """One declared node parameter.

    `default`'s Python type fixes the ROS type (bool, int, float, str, list of float/str).
    `check(value, all_values)` returns a reason string when the value is invalid.
    """

    name: str
    default: Any
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    check: Check | None = None

    def descriptor(self) -> ParameterDescriptor:
        desc = self.description
        if self.choices:
            desc += f' One of: {", ".join(self.choices)}.'
        d = ParameterDescriptor(description=desc, read_only=self.read_only)
        if isinstance(self.default, bool):
            return d
        if isinstance(self.default, int) and (self.min is not None or self.max is not None):
            d.integer_range = [IntegerRange(
                from_value=int(self.min if self.min is not None else -2**62),
                to_value=int(self.max if self.max is not None else 2**62), step=0)]
        elif isinstance(self.default, float) and (self.min is not None or self.max is not None):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.min if self.min is not None else -1e300),
                to_value=float(self.max if self.max is not None else 1e300), step=0.0)]
        return d

    def validate(self, value: Any, values: dict[str, Any]) -> str | None:
        """Reason why `value` is invalid for this parameter, or None when it is fine."""
        want = type(self.default)
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, want) or (want is int and isinstance(value, bool)):
            return (f'{self.name} must be of type {want.__name__}, got {value!r} '
                    f'({type(value).__name__}); write floats with a decimal point (1.0).')
        if isinstance(value, float) and not math.isfinite(value):
            return f'{self.name} must be finite, got {value}.'
        if self.min is not None and value < self.min:
            return f'{self.name} = {value} is below the minimum {self.min}.'
        if self.max is not None and value > self.max:
            return f'{self.name} = {value} is above the maximum {self.max}.'
        if self.choices is not None and value not in self.choices:
            return f'{self.name} = {value!r} is not one of {", ".join(self.choices)}.'
        if self.check is not None:
            return self.check(value, values)
        return None


class ParamSet:
    """The declared parameters of one node and their current values."""

    def __init__(self, node: Node, specs: Iterable[Param],
                 on_change: Callable[[dict[str, Any]], None] | None = None,
                 before_change: Callable[[dict[str, Any]], str | None] | None = None) -> None:
        self.node = node
        self.specs = {s.name: s for s in specs}
        self.on_change = on_change
        self.before_change = before_change
        self.values: dict[str, Any] = {}
        try:
            declared = node.declare_parameters(
                '', [(s.name, s.default, s.descriptor()) for s in self.specs.values()])
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterException) as exc:
            raise ConfigError(f'node {node.get_name()}: invalid parameter at start-up: {exc}'
                              ) from exc
        values = {p.name: p.value for p in declared}
        for name, value in values.items():
            spec = self.specs[name]
            if isinstance(spec.default, float) and isinstance(value, int):
                values[name] = float(value)
        for name, spec in self.specs.items():
            reason = spec.validate(values[name], values)
            if reason:
                raise ConfigError(f'node {node.get_name()}: invalid parameter at start-up: '
                                  f'{reason}')
        self.values = values
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        """Validate an update as a whole; accept all of it or none, with the reason."""
        new = dict(self.values)
        for p in params:
            if p.name not in self.specs:
                continue   # use_sim_time and other parameters the node does not own
            new[p.name] = float(p.value) if isinstance(self.specs[p.name].default, float) \
                and isinstance(p.value, int) and not isinstance(p.value, bool) else p.value
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            if spec.read_only:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} is read-only; restart the node.')
            reason = spec.validate(new[p.name], new)
            if reason:
                self.node.get_logger().warning(f'rejected parameter update: {reason}')
                return SetParametersResult(successful=False, reason=reason)
        changed = {k: v for k, v in new.items() if self.values.get(k) != v}
        reason = self.before_change(changed) if changed and self.before_change else None
        if reason:
            self.node.get_logger().warning(f'rejected parameter update: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        self.values = new
        if changed and self.on_change is not None:
            self.on_change(changed)
        return SetParametersResult(successful=True)


class Throttle:
    """Keyed log throttle: `warn(key, text)` logs each key at most once per `period_s`.

    Suppressed repeats are counted and reported with the next message of the same key.
    """

    def __init__(self, node: Node, period_s: float = 5.0) -> None:
        self.node = node
        self.period_s = period_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, key: str | None, text: str) -> None:
        """Log `text` unless `key` was logged within the period. key None: the text with its
        numbers masked (so '0.41 s old' and '0.52 s old' count as one reason)."""
        if key is None:
            key = re.sub(r'[-+]?\d+(\.\d+)?(e[-+]?\d+)?', '#', text)
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.period_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        more = f' ({n} more like this in the last {self.period_s:.0f} s)' if n else ''
        self.node.get_logger().warning(text + more)
