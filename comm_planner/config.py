"""Configuration: frozen dataclasses validated in __post_init__, strict YAML loading.

Defaults live in the dataclasses (one place). Loading a mapping with an unknown key is an error
that names the key. The core's configuration dataclasses live here (the core imports config,
never the other way round).
"""
from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from comm_planner.errors import ConfigError

T = TypeVar('T')


def from_mapping(cls: type[T], data: dict[str, Any] | None, where: str = '') -> T:
    """Build dataclass `cls` from `data`; nested dataclass fields take nested mappings.

    Unknown keys raise ConfigError naming the key and the place (`where`, e.g. a file name).
    Lists become tuples so that the frozen dataclasses stay hashable.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f'{where or cls.__name__}: expected a mapping, '
                          f'got {type(data).__name__}.')
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f'{where or cls.__name__}: unknown key(s) {", ".join(unknown)}; '
                          f'known keys: {", ".join(sorted(fields))}.')
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        hint = hints.get(key)
        if dataclasses.is_dataclass(hint) and isinstance(hint, type):
            kwargs[key] = from_mapping(hint, value, f'{where}.{key}' if where else key)
        elif isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{where or cls.__name__}: {exc}') from exc


def to_mapping(obj: Any) -> dict[str, Any]:
    """Inverse of from_mapping: a plain dict (tuples become lists) suitable for YAML."""
    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        return v
    return plain(obj)


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file with a clear error for a missing or unparsable file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f'{p}: no such file.')
    try:
        return yaml.safe_load(p.read_text(encoding='utf-8'))
    except yaml.YAMLError as exc:
        raise ConfigError(f'{p}: not valid YAML ({exc}).') from exc
