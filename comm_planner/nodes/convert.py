"""Conversions between ROS messages and the core's objects, and generic message helpers.

The only place (with the node modules) that knows both the message classes and the core:
SceneState -> core Scene (via comm_planner.io.scenes' online builder), core Plan -> Decision,
planes -> CommPlanes, beliefs -> Beliefs, and any message -> plain dict / YAML (for `echo`,
because rosidl_runtime_py is not on PyPI).

Symbols: theta_md (object's belief over the ego's mandatory-LC preference, 6 bins over [0, 9]),
theta_thwf (ego's belief over the object's headway preference, 4 bins over [-4, 0]).
"""
from __future__ import annotations

import array
import importlib
import math
from typing import Any

import numpy as np
import yaml


# -- generic message helpers -------------------------------------------------------------------
def message_class(type_name: str) -> type:
    """'pkg/msg/Name' (or 'pkg/Name') -> the Python message class."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'not a message type name: {type_name!r} (want pkg/msg/Name).')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'unknown message type {type_name!r}: {exc}') from exc


def msg_to_dict(msg: Any) -> Any:
    """A ROS message (nested) -> plain Python (dicts, lists, floats, ints, str)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: msg_to_dict(getattr(msg, name))
                for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple, array.array)):
        return [msg_to_dict(v) for v in msg]
    if isinstance(msg, np.ndarray):
        return [msg_to_dict(v) for v in msg.tolist()]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


def msg_to_yaml(msg: Any) -> str:
    """YAML text of a message as `ros2 topic echo` prints it (nan/inf spelt .nan/.inf)."""
    return yaml.safe_dump(msg_to_dict(msg), sort_keys=False, default_flow_style=None,
                          width=99)


def finite_or_nan(x: float) -> float:
    return float(x) if math.isfinite(x) else math.nan
