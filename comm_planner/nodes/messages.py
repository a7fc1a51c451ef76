"""Generic message helpers: a message class by its type name, any message as a plain dict or
YAML (for `echo`: rosidl_runtime_py is not on PyPI), stamped headers, finite floats.
"""
from __future__ import annotations

import array
import importlib
import math
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

if TYPE_CHECKING:
    pass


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


def stamped_header(msg: Any, frame_id: str) -> Any:
    """std_msgs/Header with the stamp of `msg` and `frame_id`."""
    from std_msgs.msg import Header
    return Header(stamp=msg.header.stamp, frame_id=frame_id)
