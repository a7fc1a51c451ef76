"""The model the planner runs, read from files: the core configuration (config/core.yaml) and a
weights file applied to it (`load_model`: weights path -> load and validate -> core objects).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from comm_planner.config import from_mapping, load_yaml
from comm_planner.resources import config_path

if TYPE_CHECKING:
    from comm_planner.core.game import Weights
    from comm_planner.core.plan import CoreConfig
    from comm_planner.io.weights import WeightsFile

CORE_YAML = config_path('core.yaml')


def default_weights_path() -> Path:
    """The shipped weights (config/default_weights.yaml, checkout or install)."""
    return config_path('default_weights.yaml')


def load_core_config(path: str | Path | None = None) -> CoreConfig:
    """CoreConfig from a YAML file (default: the shipped config/core.yaml), strictly: an
    unknown key anywhere is a ConfigError naming the file and the key."""
    from comm_planner.core.plan import CoreConfig
    p = Path(path) if path is not None else CORE_YAML
    return from_mapping(CoreConfig, load_yaml(p), str(p))


@dataclass(frozen=True)
class LoadedModel:
    """A weights file and what it means to the core (io.weights.to_core)."""

    path: Path
    file: WeightsFile
    weights: Weights
    core: CoreConfig
    scales: np.ndarray          # (9,) feature scales of the file


def load_model(path: str | Path | None = None, base: Any = None) -> LoadedModel:
    """Load and validate a weights file (default: the shipped weights; WeightsError with the
    reason when it is unusable) and apply it to `base` (a CoreConfig, default config/core.yaml)."""
    from comm_planner.io.weights import load_weights, to_core
    p = Path(path) if path else default_weights_path()
    wf = load_weights(p)
    weights, core, scales = to_core(wf, base)
    return LoadedModel(p, wf, weights, core, np.asarray(scales, dtype=np.float64))
