"""The comm_planner_msgs types, registered into a rosbags typestore (the ONE place that does it).

The `.msg` files in `msg_defs/msg/` are the single source of truth: rclpy sees them through the
rosidl-generated package `comm_planner_msgs`, the offline tools see them through rosbags. The
files are found, in this order:

1. `$COMM_PLANNER_MSG_DIR` (a folder holding the `*.msg` files), if set;
2. `msg_defs/msg/` next to the `comm_planner` package (a source checkout);
3. `share/comm_planner_msgs/msg/` of the installed interface package (ament index, or the
   prefix the `comm_planner_msgs` Python package is installed under).

Rosbags then computes the same RIHS01 type hashes as rosidl (checked in the tests).
"""
from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from comm_planner.errors import BagError
from comm_planner.resources import checkout_root

PACKAGE = 'comm_planner_msgs'
SCENE_STATE = f'{PACKAGE}/msg/SceneState'
VEHICLE_STATE = f'{PACKAGE}/msg/VehicleState'


def _installed_share_dirs() -> list[Path]:
    dirs: list[Path] = []
    try:   # a sourced ROS install or a venv with ament_index
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory(PACKAGE)) / 'msg')
    except Exception:   # noqa: BLE001 - not indexed / ament_index missing: try the prefixes
        pass
    for prefix in dict.fromkeys([sys.prefix, *os.environ.get('AMENT_PREFIX_PATH', '').split(
            os.pathsep)]):
        if prefix:
            dirs.append(Path(prefix) / 'share' / PACKAGE / 'msg')
    return dirs


def msg_dir() -> Path:
    """The folder holding the comm_planner_msgs `.msg` files (see module docstring)."""
    candidates: list[Path] = []
    env = os.environ.get('COMM_PLANNER_MSG_DIR')
    if env:
        candidates.append(Path(env))
    candidates.append(checkout_root() / 'msg_defs' / 'msg')
    candidates.extend(_installed_share_dirs())
    for cand in candidates:
        if (cand / 'SceneState.msg').is_file():
            return cand
    raise BagError('cannot find the comm_planner_msgs .msg files (looked in '
                   + ', '.join(str(c) for c in candidates)
                   + '); set COMM_PLANNER_MSG_DIR to the msg_defs/msg folder.')


@functools.lru_cache(maxsize=1)
def get_comm_typestore() -> Typestore:
    """A ROS 2 Jazzy typestore with every comm_planner_msgs type registered (cached)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    folder = msg_dir()
    types: dict = {}
    for path in sorted(folder.glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(encoding='utf-8'),
                                        f'{PACKAGE}/msg/{path.stem}'))
    store.register(types)
    return store


def type_hash(msgtype: str = SCENE_STATE) -> str:
    """RIHS01 hash of a registered type, as rosidl computes it."""
    return get_comm_typestore().hash_rihs01(msgtype)
