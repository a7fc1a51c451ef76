"""The model the planner and the belief updater play: a weights file loaded through
io.model.load_model with the planner's settings (safety gate, theta_pride / theta_inquiry), and
the game with the priors the beliefs carry.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from comm_planner.core.features import FeatureConfig
    from comm_planner.core.game import GameConfig, Weights
    from comm_planner.core.lattice import LatticeConfig
    from comm_planner.core.plan import CoreConfig


@dataclass
class Model:
    """Weights file + core configuration, loaded once per node."""

    path: str
    name: str
    weights_id: str
    weights: Weights
    game: GameConfig
    lattice: LatticeConfig
    features: FeatureConfig
    scales: np.ndarray    # (9,)
    theta_sc: np.ndarray  # (4,) as used (after any override)
    core: CoreConfig      # its `safety`: the gate as used
    theta_sc_overridden: bool = False   # theta_pride / theta_inquiry set apart from the file

    @property
    def n_ego(self) -> int:
        return len(self.lattice.ego_lateral_fractions) * len(self.lattice.ego_speed_offsets_mps)

    @property
    def n_obj(self) -> int:
        return len(self.lattice.obj_lateral_offsets_m) * len(self.lattice.obj_speed_offsets_mps)

    @property
    def n_t(self) -> int:
        return int(round(self.lattice.horizon_s / self.lattice.dt_s)) + 1


def load_planner_model(path: str | Path | None, theta_pride: float | None = None,
               theta_inquiry: float | None = None, safety_gate: bool = True,
               choice: str | None = None) -> Model:
    """Load and validate a weights file (WeightsError with the reason when it is unusable).

    theta_pride / theta_inquiry: planner settings that replace the file's values (None or NaN:
    the file's); safety_gate: the safety gate (core.safety) on or off; choice: the choice rule
    (core.plan.choose; None: config/core.yaml's planner.choice).
    """
    from comm_planner.core.plan import override_theta_sc
    from comm_planner.io.model import load_model
    m = load_model(path)
    p, wf, weights, core_cfg, scales = m.path, m.file, m.weights, m.core, m.scales
    given = {k: float(v) for k, v in (('pride', theta_pride), ('inquiry', theta_inquiry))
             if v is not None and not math.isnan(float(v))}
    if given:
        weights = override_theta_sc(weights, **given)
    if core_cfg.safety.enabled != bool(safety_gate):
        core_cfg = dataclasses.replace(
            core_cfg, safety=dataclasses.replace(core_cfg.safety, enabled=bool(safety_gate)))
    if choice is not None and choice != core_cfg.planner.choice:
        core_cfg = dataclasses.replace(
            core_cfg, planner=dataclasses.replace(core_cfg.planner, choice=choice))
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    return Model(str(p), wf.model, digest, weights, core_cfg.game, core_cfg.lattice,
                 core_cfg.features, np.asarray(scales, dtype=np.float64),
                 weights.theta_sc.detach().numpy().copy(), core_cfg, bool(given))


def priors_from_beliefs(b: Any) -> tuple[np.ndarray, np.ndarray]:
    return (np.asarray(b.theta_md.prior, dtype=np.float64),
            np.asarray(b.theta_thwf.prior, dtype=np.float64))
