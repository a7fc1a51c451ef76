"""THE weight-dependent communicative game (paper 3-1 .. 3-4), torch float64, differentiable.

This module is the one implementation of the equations that depend on the weights; the online
planner (core/plan.py) and the calibration (calib/) both call `to_tensors` once per scene and
`play` per weight vector. The weight-independent features come from core/features.py.

Symbols (code -> paper), shapes with E = n ego candidates, O = n object candidates,
M = n theta_md bins, Q = n theta_THWF bins, T = n time samples:
    theta_e, theta_o (9,)   theta_E, theta_O: functional weights (eq:6), FEATURE_NAMES order
    theta_sc (4,)           weights of F = [R_SI, R_pride, R_inquiry, R_benef] (eq:thetaF)
    md (M,)                 bin centres of theta~_E^md (object's second-order belief), 5-1
    thwf (Q,)               bin centres of theta~_O^THWF (ego's first-order belief), 5-1
    log_p0_md, log_p0_thwf  log P0: priors over the bins (core/priors.py)
    log_p_l0 (M, E)         log P_L0(zeta_E | x0, theta_md)                    eq:probs
    log_mu_md (E, M)        log mu(theta_md | zeta_E)                          sec 3-1 (Bayes)
    p_lc (E, M, O)          p(zeta'_LC): ego's predicted next-horizon lane change   sec 3-2
    vf (E, M, O)            virtual front-risk feature f_risk_f of the object  sec 3-2
    log_p_l1 (E, M, Q, O)   log P_L1(zeta_O | zeta_E, theta_md, theta_THWF)    sec 3-2
    F (E, 4)                [R_SI, R_pride, R_inquiry, R_benef] expected over mu   eq:thetaF
    log_p_ego (E,)          log P(zeta_E | x0)                                 eq:probs-e
    prejudice               D_KL[P(theta_THWF | zeta_O*, zeta_E*) || P0]       eq:preju, obj_clar

The equations as implemented are listed in docs/core.md (one line per step) and in play() below.
Modelling choices taken here (all documented in docs/core.md):
  * next-horizon features are normalised with the scales of the features they stand for
    (next_d_front: thwf_risk, next_rear: thwb_risk, next_md: md);
  * the expectations of the affordance conditions C_EX and C_LI are both taken over the object's
    predicted response P(zeta_O | zeta_E) = sum_m mu sum_q P0 P_L1, outside the E over theta_md
    (as in eq:sc inqui, where the affordance factor multiplies E_theta_md I);
  * a utility that is switched off is 0 in F (and not computed); an affordance that is switched
    off is the factor e^0 = 1.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import torch

from comm_planner.core import info
from comm_planner.core.features import (
    FEATURE_NAMES, I_COLLISION, I_MD, I_SOCIAL, I_THWB, I_THWF, N_FEATURES, FeatureConfig,
    SceneFeatures)
from comm_planner.core.names import SC_NAMES  # noqa: F401 (re-exported)
from comm_planner.core.priors import BinsConfig, PriorConfig, prior_probs
from comm_planner.core.readings import LEGACY_READING, READINGS  # noqa: F401 (re-exported)
from comm_planner.errors import ConfigError, SceneError, WeightsError

DTYPE = torch.float64
INQUIRY_MODES = ('mi', 'minkl', 'maxkl')
COLLISION_WEIGHT = -10.0       # fixed weight of the collision feature (3-1-L_0)
RISK_WEIGHT_CAP = -0.01        # thwf_risk and social_impact weights are at most this (3-1-L_0)


# --------------------------------------------------------------------------------------------
# configuration and weights

@dataclass(frozen=True)
class GameConfig:
    """Settings of the game (the `game:` section of config/core.yaml).

    Bins and priors as in paper 5-1 / 5-5; switches for the ablations of 5-7: each utility
    (use_*), each affordance, and the inquiry variant ('mi' = mutual information, eq:sc
    info-inqui; 'minkl' = min over adjacent theta_THWF bins q of KL(P_L1(.|q) || P_L1(.|q+1)),
    ref. yu2023; 'maxkl' = max over ordered pairs q != q'). sigma_next: the scale of the
    next-move prediction (sec 3-2): the standard deviation of the Gaussian approximation, or the
    divisor of the linear difference [-]. The channel readings (READINGS, docs/core.md):
    feature_scales, thwf_feature, virtual_mix, missing_leader, next_move, next_md_weight.
    """

    md_bins: BinsConfig = BinsConfig(0.0, 9.0, 6)
    thwf_bins: BinsConfig = BinsConfig(-4.0, 0.0, 4)
    prior_md: PriorConfig = PriorConfig('uniform')
    prior_thwf: PriorConfig = PriorConfig('uniform')
    use_si: bool = True
    use_pride: bool = True
    use_inquiry: bool = True
    use_benef: bool = True
    expression_affordance: bool = True
    listening_affordance: bool = True
    inquiry_mode: str = 'mi'
    sigma_next: float = 30.0
    feature_scales: str = 'dataset'
    thwf_feature: str = 'raw'
    virtual_mix: str = 'headway'
    missing_leader: str = 'cap'
    next_move: str = 'gaussian'
    next_md_weight: str = 'belief'

    def __post_init__(self) -> None:
        for name, allowed in READINGS.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f'game.{name} must be one of {allowed}, '
                                  f'got {getattr(self, name)!r}.')
        for name in ('use_si', 'use_pride', 'use_inquiry', 'use_benef',
                     'expression_affordance', 'listening_affordance'):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f'game.{name} must be true or false, '
                                  f'got {getattr(self, name)!r}.')
        for name in ('md_bins', 'thwf_bins'):
            if not isinstance(getattr(self, name), BinsConfig):
                raise ConfigError(f'game.{name} must be a mapping with lo, hi, n.')
        for name in ('prior_md', 'prior_thwf'):
            if not isinstance(getattr(self, name), PriorConfig):
                raise ConfigError(f'game.{name} must be a mapping with at least a name.')
        if self.inquiry_mode not in INQUIRY_MODES:
            raise ConfigError(f'game.inquiry_mode must be one of {INQUIRY_MODES}, '
                              f'got {self.inquiry_mode!r}.')
        if self.inquiry_mode != 'mi' and self.thwf_bins.n < 2:
            raise ConfigError(f'game.inquiry_mode {self.inquiry_mode!r} compares theta_THWF bins '
                              'and needs thwf_bins.n >= 2.')
        if not (isinstance(self.sigma_next, (int, float)) and math.isfinite(self.sigma_next)
                and self.sigma_next > 0):
            raise ConfigError('game.sigma_next must be a positive number, '
                              f'got {self.sigma_next!r}.')
        # evaluate the priors now so that a prior that does not match its bins fails at load time
        _ = self.p0_md, self.p0_thwf

    @cached_property
    def md_centers(self) -> np.ndarray:
        """(M,) theta_md bin centres."""
        return self.md_bins.centers

    @cached_property
    def thwf_centers(self) -> np.ndarray:
        """(Q,) theta_THWF bin centres."""
        return self.thwf_bins.centers

    @cached_property
    def p0_md(self) -> np.ndarray:
        """(M,) prior P0(theta_md)."""
        return prior_probs(self.prior_md, self.md_bins, 'game.prior_md')

    @cached_property
    def p0_thwf(self) -> np.ndarray:
        """(Q,) prior P0(theta_THWF)."""
        return prior_probs(self.prior_thwf, self.thwf_bins, 'game.prior_thwf')

    @cached_property
    def _consts(self) -> dict[str, torch.Tensor]:
        """Torch constants of the bins and priors (built once per config).

        Built as normal tensors even when first needed under torch.inference_mode(), so that a
        config used by the planner can later be used with autograd (calibration).
        """
        with torch.inference_mode(False):
            return self._build_consts()

    def _build_consts(self) -> dict[str, torch.Tensor]:
        return {
            'md': torch.as_tensor(self.md_centers, dtype=DTYPE),
            'thwf': torch.as_tensor(self.thwf_centers, dtype=DTYPE),
            'sc_mask': torch.tensor([self.use_si, self.use_pride, self.use_inquiry,
                                     self.use_benef], dtype=DTYPE),
            **self._prior_consts(),
        }

    def _prior_consts(self) -> dict[str, torch.Tensor]:
        p0_md = torch.as_tensor(self.p0_md, dtype=DTYPE)
        p0_thwf = torch.as_tensor(self.p0_thwf, dtype=DTYPE)
        return {'p0_md': p0_md, 'log_p0_md': torch.log(p0_md),
                'p0_thwf': p0_thwf, 'log_p0_thwf': torch.log(p0_thwf)}

    def with_priors(self, probs_md: Sequence[float] | np.ndarray,
                    probs_thwf: Sequence[float] | np.ndarray) -> GameConfig:
        """This config with explicit ('custom') priors over the two belief bins.

        Equal to dataclasses.replace(self, prior_md=PriorConfig('custom', probs=...), ...) (the
        priors validated by prior_probs, ConfigError as there), without validating the other
        settings again and with this config's bin constants shared: the closed loop and the
        nodes change only the priors, every cycle."""
        pm = PriorConfig('custom', probs=tuple(float(x) for x in probs_md))
        pt = PriorConfig('custom', probs=tuple(float(x) for x in probs_thwf))
        new = object.__new__(GameConfig)
        for f in dataclasses.fields(self):
            object.__setattr__(new, f.name, getattr(self, f.name))
        object.__setattr__(new, 'prior_md', pm)
        object.__setattr__(new, 'prior_thwf', pt)
        _ = new.p0_md, new.p0_thwf          # a prior that does not match its bins fails here
        base = self._consts
        with torch.inference_mode(False):
            new.__dict__['_consts'] = {'md': base['md'], 'thwf': base['thwf'],
                                       'sc_mask': base['sc_mask'], **new._prior_consts()}
        for name in ('md_centers', 'thwf_centers'):
            new.__dict__[name] = getattr(self, name)
        return new


def _as_vector(value: Any, names: Sequence[str], what: str) -> torch.Tensor:
    """A (len(names),) float64 tensor from a tensor/array/sequence or a name -> value mapping."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(names))
        missing = [n for n in names if n not in value]
        if unknown or missing:
            raise WeightsError(f'{what}: unknown names {unknown}, missing names {missing}; '
                               f'expected exactly {list(names)}.')
        value = [float(value[n]) for n in names]
    t = value.to(DTYPE) if isinstance(value, torch.Tensor) else torch.as_tensor(
        np.asarray(value, dtype=float), dtype=DTYPE)
    if t.shape != (len(names),):
        raise WeightsError(f'{what}: expected {len(names)} values ({", ".join(names)}), '
                           f'got shape {tuple(t.shape)}.')
    if not bool(torch.isfinite(t.detach()).all()):
        raise WeightsError(f'{what}: weights must be finite, got {t.detach().tolist()}.')
    return t


@dataclass
class Weights:
    """theta_E (9,), theta_O (9,) in FEATURE_NAMES order and theta_sc (4,) in SC_NAMES order.

    Accepts tensors (kept as they are, so that they can require grad), arrays, sequences or
    name -> value mappings; raises WeightsError on wrong names, shapes or non-finite values.
    The fixed/capped entries are applied by `effective_weights`, not stored here.
    """

    theta_e: torch.Tensor
    theta_o: torch.Tensor
    theta_sc: torch.Tensor

    def __post_init__(self) -> None:
        self.theta_e = _as_vector(self.theta_e, FEATURE_NAMES, 'theta_e')
        self.theta_o = _as_vector(self.theta_o, FEATURE_NAMES, 'theta_o')
        self.theta_sc = _as_vector(self.theta_sc, SC_NAMES, 'theta_sc')

    @classmethod
    def from_values(cls, theta_e: Any, theta_o: Any, theta_sc: Any) -> Weights:
        """Weights from tensors, arrays, sequences or name -> value mappings (typed entry)."""
        return cls(_as_vector(theta_e, FEATURE_NAMES, 'theta_e'),
                   _as_vector(theta_o, FEATURE_NAMES, 'theta_o'),
                   _as_vector(theta_sc, SC_NAMES, 'theta_sc'))

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the game's memo of the effective weights (_played_weights)."""
        return {k: v for k, v in self.__dict__.items() if k != '_played'}

    def largest(self) -> str:
        """The weight of largest magnitude, e.g. 'theta_e.speed = 1e+308' (what an error about a
        game that is not finite names)."""
        items = [(f'{what}.{k}', v) for what, m in self.to_mappings().items()
                 for k, v in m.items()]
        key, v = max(items, key=lambda kv: abs(kv[1]))
        return f'{key} = {v:g}'

    def to_mappings(self) -> dict[str, dict[str, float]]:
        """{'theta_e': {name: value}, 'theta_o': ..., 'theta_sc': ...} (plain floats)."""
        return {
            'theta_e': dict(zip(FEATURE_NAMES, self.theta_e.detach().tolist())),
            'theta_o': dict(zip(FEATURE_NAMES, self.theta_o.detach().tolist())),
            'theta_sc': dict(zip(SC_NAMES, self.theta_sc.detach().tolist())),
        }


def default_weights() -> Weights:
    """Documented default weights, used until a calibrated weights file is given.

    NOT calibrated: hand-set placeholders on normalised features (f / scale, scale = mean |f|).
    Signs follow Huang et al. 2022 (the paper's ref. huang2022): efficiency (speed) rewarded,
    comfort (|a_x|, |a_y|, |jerk|), risk (THWF, THWB) and social impact penalised, magnitudes O(1).
    collision -10 is the paper's fixed weight (3-1-L_0). theta_E[md] = 4.5 and theta_O[thwf] = -2
    are the centres of the theta_md range [0, 9] and the theta_THWF range [-4, 0] (5-1): the
    ego's own md preference and the object's headway preference at the middle of the beliefs.
    The object has no mandatory-lane-change reward (theta_O[md] = 0).
    theta_sc = [1, 1, 1, 0]: self-interest, pride and inquiry at unit weight, beneficence off.
    """
    theta_e = {'speed': 1.0, 'accel_x': -0.5, 'accel_y': -0.5, 'jerk': -0.2,
               'thwf_risk': -1.0, 'thwb_risk': -0.5, 'collision': COLLISION_WEIGHT,
               'social_impact': -0.5, 'md': 4.5}
    theta_o = {'speed': 1.0, 'accel_x': -0.5, 'accel_y': -0.5, 'jerk': -0.2,
               'thwf_risk': -2.0, 'thwb_risk': -0.5, 'collision': COLLISION_WEIGHT,
               'social_impact': -0.5, 'md': 0.0}
    theta_sc = {'si': 1.0, 'pride': 1.0, 'inquiry': 1.0, 'benef': 0.0}
    return Weights.from_values(theta_e, theta_o, theta_sc)


_CAP = torch.full((N_FEATURES,), math.inf, dtype=DTYPE)
_CAP[[I_THWF, I_SOCIAL]] = RISK_WEIGHT_CAP
_IS_COLLISION = torch.zeros(N_FEATURES, dtype=torch.bool)
_IS_COLLISION[I_COLLISION] = True
_NOT_MD = torch.ones(N_FEATURES, dtype=DTYPE)
_NOT_MD[I_MD] = 0.0
_NOT_THWF = torch.ones(N_FEATURES, dtype=DTYPE)
_NOT_THWF[I_THWF] = 0.0


def effective_weights(w: Weights) -> tuple[torch.Tensor, torch.Tensor]:
    """(theta_E, theta_O) as the game uses them (3-1-L_0), for both agents: the collision weight
    fixed at -10, the thwf_risk and social_impact weights capped at <= -0.01 (no gradient flows
    through a fixed weight or one above its cap; at the cap it does)."""
    both = torch.stack((w.theta_e, w.theta_o))
    # where, not minimum: at the cap itself the gradient flows in full (a bounded optimiser puts
    # an active weight exactly on its bound and needs the gradient there)
    both = torch.where(both > _CAP, _CAP, both)
    both = torch.where(_IS_COLLISION, _COLLISION_W, both)
    return both[0], both[1]


_COLLISION_W = torch.tensor(COLLISION_WEIGHT, dtype=DTYPE)


def _played_weights(w: Weights) -> tuple[torch.Tensor, torch.Tensor]:
    """effective_weights(w), kept on `w` for the inference-mode games of one set of weights
    (the planner's and the belief update's, every cycle): recomputed when a weight tensor was
    replaced or changed in place (its version counter), never kept for weights that need a
    gradient or outside inference mode."""
    te, to = w.theta_e, w.theta_o
    if not torch.is_inference_mode_enabled() or te.requires_grad or to.requires_grad \
            or te.is_inference() or to.is_inference():
        return effective_weights(w)
    key = (te, to, te._version, to._version)
    memo = w.__dict__.get('_played')
    if memo is not None and memo[0][0] is te and memo[0][1] is to \
            and memo[0][2:] == key[2:]:
        return memo[1]
    out = effective_weights(w)
    w.__dict__['_played'] = (key, out)
    return out


# --------------------------------------------------------------------------------------------
# per-scene tensors (weight-independent, cached)

@dataclass(frozen=True)
class SceneTensors:
    """Normalised, weight-independent tensors of one scene (built once by `to_tensors`)."""

    f_e0: torch.Tensor          # (E, 9) ego features vs the constant-speed object (level-0)
    f_e: torch.Tensor           # (E, O, 9) ego features vs each object candidate
    f_o: torch.Tensor           # (E, O, 9) object features (thwf_risk slot: real leader)
    neg_thw_lead: torch.Tensor  # (E, O, T) -THW_O to the real leader [s]
    neg_thw_delta: torch.Tensor  # (E, O, T) -(THW'_O to the ego - THW_O to the leader) [s]
    next_front: torch.Tensor    # (E, O) next_d_front / scale[thwf_risk]
    next_rear: torch.Tensor     # (E, O) next_rear / scale[thwb_risk]
    next_md: torch.Tensor       # (E, O) next_md / scale[md]
    c_ex: torch.Tensor          # (E, O) C_EX = C_CF + C_LC
    c_li: torch.Tensor          # (E, O) C_LI = C_IF (C_CF - C_LC)
    inv_scale_thwf: Any         # 1 / scale[thwf_risk] (float; (S, 1, 1, 1) tensor when batched)
    # for the channel readings other than virtual_mix = 'headway' with missing_leader = 'cap'
    # (READINGS): weight-independent parts of the virtual feature; None when to_tensors was
    # asked for the tensors of a game that does not read them (`needs_reading_tensors`)
    neg_thw_led: torch.Tensor | None     # (E, O, T) -THW_O where a real leader is in range,
                                         # else -inf
    risk_lead: torch.Tensor | None       # (E, O) sum_t exp(-THW_O) (missing leader at the cap)
    risk_lead_led: torch.Tensor | None   # (E, O) sum_t exp(-THW_O), samples with a real leader
    risk_virt: torch.Tensor | None       # (E, O) sum_t exp(-THW'_O)
    risk_virt_free: torch.Tensor | None  # (E, O) sum_t exp(-THW'_O), samples without a leader
    feature_scales: str = 'dataset'   # the normalisation the tensors were built with
    # (first, inverse) over the object candidates: the columns of neg_thw_lead, neg_thw_delta
    # and the next_* tensors are bitwise equal within a group (core.features.ObjectGroups),
    # so the virtual front is computed once per group (a batch: the groups that hold in each
    # of its scenes); None: every candidate
    obj_groups: tuple[torch.Tensor, torch.Tensor] | None = None
    # neg_thw_lead and neg_thw_delta on the groups' first candidates (..., E, G, T), which the
    # virtual front reads (weight-independent: taken once per scene or batch, not per game)
    grouped_thw: tuple[torch.Tensor, torch.Tensor] | None = None

    @property
    def n_ego(self) -> int:
        return int(self.f_e.shape[-3])

    @property
    def n_obj(self) -> int:
        return int(self.f_e.shape[-2])


def scales_vector(scales: Any) -> np.ndarray:
    """(9,) positive finite feature scales from an array/sequence or a name -> scale mapping."""
    if isinstance(scales, Mapping):
        unknown = sorted(set(scales) - set(FEATURE_NAMES))
        missing = [n for n in FEATURE_NAMES if n not in scales]
        if unknown or missing:
            raise ConfigError(f'scales: unknown features {unknown}, missing {missing}; '
                              f'expected {list(FEATURE_NAMES)}.')
        scales = [scales[n] for n in FEATURE_NAMES]
    arr = np.asarray(scales, dtype=float)
    if arr.shape != (N_FEATURES,):
        raise ConfigError(f'scales: expected {N_FEATURES} values, got shape {arr.shape}.')
    if not (np.isfinite(arr).all() and (arr > 0).all()):
        raise ConfigError(f'scales must be finite and positive, got {arr.tolist()}.')
    return arr


def _checked(features: SceneFeatures, name: str, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(getattr(features, name), dtype=float)
    if arr.shape != shape:
        raise SceneError(f'SceneFeatures.{name} has shape {arr.shape}, expected {shape}.')
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise SceneError(f'SceneFeatures.{name} holds NaN/inf (first at index {bad}); '
                         'check the scene state and the feature computation.')
    return arr


def scene_scales(features: SceneFeatures, fallback: np.ndarray) -> np.ndarray:
    """(9,) the reading feature_scales = 'scene': mean |f| over this scene's (ego, object)
    candidate pairs, both agents pooled (the statistic of core.features.feature_scales, taken
    over one scene); a feature that is 0 throughout the scene keeps its `fallback` scale."""
    total = np.zeros(N_FEATURES)
    count = 0
    for f in (features.f_ego, features.f_obj):
        f = np.asarray(f, dtype=float)
        total += np.abs(f).reshape(-1, N_FEATURES).sum(0)
        count += f.shape[0] * f.shape[1]
    own = total / max(count, 1)
    return np.where(np.isfinite(own) & (own > 0), own, fallback)


READING_FIELDS = ('neg_thw_led', 'risk_lead', 'risk_lead_led', 'risk_virt', 'risk_virt_free')


def needs_reading_tensors(cfg: GameConfig) -> bool:
    """Whether the game of `cfg` reads SceneTensors' READING_FIELDS (every channel reading but
    virtual_mix = 'headway' with missing_leader = 'cap')."""
    return not (cfg.virtual_mix == 'headway' and cfg.missing_leader == 'cap')


def to_tensors(features: SceneFeatures, scales: Any, feature_scales: str = 'dataset',
               thw_cap_s: float = FeatureConfig.thw_cap_s,
               for_game: GameConfig | None = None) -> SceneTensors:
    """Normalise the weight-independent features of one scene and move them to torch (once).

    scales: (9,) per-feature scales (array or name -> scale), computed over a whole data set by
    core.features.feature_scales. feature_scales (the reading of GameConfig.feature_scales):
    'dataset' normalises with `scales`; 'scene' with the scene's own scales (scene_scales, with
    `scales` where a feature is 0 throughout the scene). thw_cap_s: the features' headway cap
    (FeatureConfig.thw_cap_s); a headway at the cap means "no real leader in range" for the
    reading missing_leader = 'none'. for_game: build only the tensors the game of this config
    reads (READING_FIELDS None when it does not read them: two full-size exponentials fewer for
    the default reading; playing those tensors with a reading that needs them is a ConfigError);
    None: the tensors of every reading (calibration plays several readings on one scene).
    Raises SceneError for empty lattices, shape mismatches and NaN/inf, ConfigError for invalid
    scales or reading.
    """
    sc = scales_vector(scales)
    if feature_scales not in READINGS['feature_scales']:
        raise ConfigError(f'feature_scales must be one of {READINGS["feature_scales"]}, '
                          f'got {feature_scales!r}.')
    f_ego = np.asarray(features.f_ego, dtype=float)
    if f_ego.ndim != 3 or f_ego.shape[2] != N_FEATURES:
        raise SceneError(f'SceneFeatures.f_ego must have shape (n_ego, n_obj, {N_FEATURES}), '
                         f'got {f_ego.shape}.')
    n_e, n_o = f_ego.shape[:2]
    if n_e < 1 or n_o < 1:
        raise SceneError(f'empty lattice: {n_e} ego and {n_o} object candidates; both lattices '
                         'need at least one candidate (check the lattice grids).')
    thw_lead = np.asarray(features.thw_obj_lead, dtype=float)
    if thw_lead.ndim != 3 or thw_lead.shape[2] < 1:
        raise SceneError(f'SceneFeatures.thw_obj_lead must have shape (n_ego, n_obj, n_t) with '
                         f'n_t >= 1, got {thw_lead.shape}.')
    n_t = thw_lead.shape[2]
    f_ego = _checked(features, 'f_ego', (n_e, n_o, N_FEATURES))
    f_ego_l0 = _checked(features, 'f_ego_l0', (n_e, N_FEATURES))
    f_obj = _checked(features, 'f_obj', (n_e, n_o, N_FEATURES))
    thw_lead = _checked(features, 'thw_obj_lead', (n_e, n_o, n_t))
    thw_ego = _checked(features, 'thw_obj_ego', (n_e, n_o, n_t))
    nxt = {k: _checked(features, k, (n_e, n_o)) for k in ('next_d_front', 'next_rear', 'next_md')}
    c_cf = _checked(features, 'c_cf', (n_e, n_o))
    c_lc = _checked(features, 'c_lc', (n_e, n_o))
    c_if = _checked(features, 'c_if', (n_e,))

    if feature_scales == 'scene':
        sc = scene_scales(features, sc)

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(a), dtype=DTYPE)

    with torch.inference_mode(False):   # cached tensors must serve autograd too
        reading: dict[str, torch.Tensor | None] = dict.fromkeys(READING_FIELDS)
        if for_game is None or needs_reading_tensors(for_game):
            # a real leader (FV2, or the ego once in the target lane) is "in range" below the cap
            led = thw_lead < thw_cap_s
            r_lead_t = np.exp(-thw_lead)
            r_virt_t = np.exp(-thw_ego)
            reading = {'neg_thw_led': t(np.where(led, -thw_lead, -np.inf)),
                       'risk_lead': t(r_lead_t.sum(-1)),
                       'risk_lead_led': t((r_lead_t * led).sum(-1)),
                       'risk_virt': t(r_virt_t.sum(-1)),
                       'risk_virt_free': t((r_virt_t * ~led).sum(-1))}
        groups = features.obj_groups
        obj_groups = grouped_thw = None
        if groups is not None and len(groups.first) < n_o and groups.holds(features):
            first = np.asarray(groups.first, dtype=np.intp)
            obj_groups = (torch.as_tensor(first, dtype=torch.int64),
                          torch.as_tensor(groups.inverse, dtype=torch.int64))
            grouped_thw = (t(-thw_lead[:, first]), t(-(thw_ego[:, first] - thw_lead[:, first])))
        return SceneTensors(
            **reading, feature_scales=feature_scales, obj_groups=obj_groups,
            grouped_thw=grouped_thw,
            f_e0=t(f_ego_l0 / sc), f_e=t(f_ego / sc), f_o=t(f_obj / sc),
            neg_thw_lead=t(-thw_lead), neg_thw_delta=t(-(thw_ego - thw_lead)),
            next_front=t(nxt['next_d_front'] / sc[I_THWF]),
            next_rear=t(nxt['next_rear'] / sc[I_THWB]),
            next_md=t(nxt['next_md'] / sc[I_MD]),
            c_ex=t(c_cf + c_lc), c_li=t(c_if[:, None] * (c_cf - c_lc)),
            inv_scale_thwf=float(1.0 / sc[I_THWF]))


# --------------------------------------------------------------------------------------------
# the game

@dataclass
class GameResult:
    """Everything `play` computes for one scene (torch tensors; shapes as in the module doc)."""

    log_p_l0: torch.Tensor            # (M, E)
    log_mu_md: torch.Tensor           # (E, M)
    p_lc: torch.Tensor                # (E, M, O)
    vf: torch.Tensor                  # (E, M, O) normalised virtual front risk
    log_p_l1: torch.Tensor            # (E, M, Q, O)
    log_p_obj_given_ego_md: torch.Tensor  # (E, M, O) log sum_q P0 P_L1: object response given m
    log_p_obj_given_ego: torch.Tensor     # (E, O) log P(zeta_O | zeta_E), marginal over beliefs
    F: torch.Tensor                   # (E, 4) [R_SI, R_pride, R_inquiry, R_benef]; off -> 0
    log_p_ego: torch.Tensor           # (E,) log P(zeta_E | x0)
    functional: torch.Tensor          # (E, 9) theta_E[k] E[f_E,k]: per-feature part of R_SI
    kl_md: torch.Tensor               # (E,) D_KL[mu(.|zeta_E) || P0(theta_md)] [nats]
    inquiry_md: torch.Tensor          # (E, M) I_m(zeta_E) (before the affordance factor) [nats]
    affordance_ex: torch.Tensor       # (E,) e^{E[C_EX]} (1 when the affordance is off)
    affordance_li: torch.Tensor       # (E,) e^{E[C_LI]} (1 when the affordance is off)
    log_p0_md: torch.Tensor           # (M,)
    log_p0_thwf: torch.Tensor         # (Q,)

    def at(self, i: int) -> GameResult:
        """Scene i of a batched result (`play_batch`, `play` on `stack_tensors`): every field
        indexed on its leading scene axis (views, no copies)."""
        return GameResult(**{f.name: getattr(self, f.name)[i]
                             for f in dataclasses.fields(self)})


VF_ROWS = 16   # (scene, ego) rows per block of the virtual front: 16 x O x M x T in cache
VF_ONE_BLOCK = 1 << 18   # up to this many elements (2 MiB, one planning scene): one block


class _VirtualFront(torch.autograd.Function):
    """vf = sum_t exp(a_t + p d_t): p (E, M, O), a = -THW_O, d = -(THW'_O - THW_O) (E, O, T).

    The largest tensor of the game is exp(.) over (E, M, O, T); autograd would keep it and pass
    over it three more times in the backward. Here the forward also gives the derivative
    d/dp = sum_t d_t exp(a_t + p d_t) (one batched matrix-vector product, only when a gradient
    is needed); the backward is then a product of (E, M, O) tensors (test_game_batched.py checks
    it with gradcheck). A batch of scenes forms and reduces the exponent in blocks of VF_ROWS
    (scene, ego) rows in one reused buffer that stays in cache, instead of one (S, E, O, M, T)
    tensor (7.5 M float64 for a calibration batch, whose fresh pages cost more than the
    arithmetic); one planning scene (below VF_ONE_BLOCK elements) is one block. The same
    operations on the same numbers, block by block.
    """

    @staticmethod
    def forward(ctx: Any, p: torch.Tensor, a: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        grad = ctx.needs_input_grad[0]
        n_o, n_t = a.shape[-2:]
        n_m = p.shape[-2]
        lead = a.shape[:-2]
        pf = p.transpose(-1, -2).reshape(-1, n_o, n_m, 1)                   # (R, O, M, 1)
        af = a.reshape(-1, n_o, 1, n_t)                                      # (R, O, 1, T)
        df = d.reshape(-1, n_o, 1, n_t)
        n = af.shape[0]
        rows = n if n * n_o * n_m * n_t <= VF_ONE_BLOCK else VF_ROWS
        vf = torch.empty((n, n_o, n_m), dtype=a.dtype)
        dv = torch.empty((n, n_o, n_m, 1), dtype=a.dtype) if grad else None
        buf = torch.empty((min(rows, n), n_o, n_m, n_t), dtype=a.dtype)
        for s in range(0, n, rows):
            k = min(rows, n - s)
            e = buf[:k]
            torch.addcmul(af[s:s + k], pf[s:s + k], df[s:s + k], out=e)     # (k, O, M, T)
            e.exp_()
            torch.sum(e, -1, out=vf[s:s + k])
            if dv is not None:
                torch.matmul(e, df[s:s + k].transpose(-1, -2), out=dv[s:s + k])
        if dv is not None:
            ctx.save_for_backward(dv.reshape(*lead, n_o, n_m).transpose(-1, -2))
        return vf.reshape(*lead, n_o, n_m).transpose(-1, -2)                # (..., E, M, O)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, None, None]:
        (dv,) = ctx.saved_tensors
        return grad * dv, None, None


def _grouped_virtual_front(p: torch.Tensor, t: SceneTensors) -> torch.Tensor:
    """The virtual front (E, M, O) of step 3, computed once per group of object candidates
    (SceneTensors.obj_groups) and copied to the group's members.

    Within a group p, a and d are bitwise equal (their inputs are, and they are formed element
    by element), so without a gradient the values are bit for bit those of every candidate.
    With a gradient autograd sums the members' gradients into the group's first candidate
    (index_select's backward) before the product with the derivative: the same gradient, in
    another order of summation (within a few ulps; test_object_groups.py)."""
    if t.obj_groups is None or t.grouped_thw is None:
        return _VirtualFront.apply(p, t.neg_thw_lead, t.neg_thw_delta)
    first, inverse = t.obj_groups
    vf = _VirtualFront.apply(p.index_select(-1, first), *t.grouped_thw)
    return vf.index_select(-1, inverse)


def inquiry_md(log_p_l1: torch.Tensor, log_p_obj_md: torch.Tensor, p0_thwf: torch.Tensor,
                mode: str, p_l1: torch.Tensor | None = None) -> torch.Tensor:
    """I_m(zeta_E) (E, M): the listening-channel information of eq:sc info-inqui and variants.
    p_l1: exp(log_p_l1) when the caller has it (play, without a gradient)."""
    if mode == 'mi':
        # sum_q P0(q) KL(P_L1(. | e, m, q) || sum_q' P0(q') P_L1(. | e, m, q'))
        kls = info.kl(log_p_l1, log_p_obj_md.unsqueeze(-2), dim=-1, p=p_l1)  # (E, M, Q)
        return _wdot(kls, p0_thwf)
    if mode == 'minkl':
        # worst case over adjacent bins (ref. yu2023): min_q KL(P_q || P_{q+1})
        kls = info.kl(log_p_l1[..., :-1, :], log_p_l1[..., 1:, :], dim=-1)   # (E, M, Q-1)
        return kls.min(dim=-1).values
    # 'maxkl': max over ordered pairs q != q' of KL(P_q || P_q')
    kls = info.kl(log_p_l1.unsqueeze(-2), log_p_l1.unsqueeze(-3), dim=-1)  # (E, M, Q, Q)
    q = kls.shape[-1]
    off = ~torch.eye(q, dtype=torch.bool)
    return kls[..., off].max(dim=-1).values


def _wdot(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """x (..., K) . w over the last axis: w (K,) one weight vector (x @ w, as always); w (S, K)
    one vector per scene of a batch of episodes (`play_batch`; x (S, ..., K))."""
    if w.ndim == 1:
        return x @ w
    return (x @ w.reshape(w.shape[0], *(1,) * (x.ndim - 3), w.shape[1], 1)).squeeze(-1)


def _coef(w: torch.Tensor, i: int, n: int) -> torch.Tensor:
    """Entry i of a weight vector: a scalar for w (K,); for w (S, K) the (S, 1 x n) column that
    broadcasts against an (S, ...) tensor with n trailing axes."""
    return w[i] if w.ndim == 1 else w[:, i].reshape(-1, *(1,) * n)


def _lead(v: torch.Tensor, n: int, ndim: int = 1) -> torch.Tensor:
    """A prior of `ndim` axes as it is (one scene), or, with a leading scene axis (S, ...), with
    n singleton axes inserted after S (to broadcast against (S, <n axes>, ...))."""
    if v.ndim == ndim:
        return v
    return v.reshape(v.shape[0], *(1,) * n, *v.shape[1:])


def ego_log_probs(utilities: torch.Tensor, theta_sc: torch.Tensor) -> torch.Tensor:
    """(..., E) log P(zeta_E | x0) = log_softmax(F . theta_sc) over the ego candidates
    (eq:probs-e), from utilities F (..., E, 4); a leading scene axis is allowed, and theta_sc
    (S, 4) gives each scene of a batch its own. Step 6 of `play`; calibration's theta_sc stage
    applies it to F cached at fixed theta_E, theta_O."""
    return torch.log_softmax(_wdot(utilities, theta_sc), dim=-1)


def _level0(f_e0: torch.Tensor, th_e: torch.Tensor, c: dict[str, torch.Tensor]
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 1 of `play`: level-0 decoder and the object's posterior over theta_md.

    R0[m, e] = theta_E (md slot -> theta_md[m]) . F_E0[e] (eq:probs); mu(m | e) by Bayes
    (sec 3-1). Returns log P_L0 (..., M, E) and log mu (..., E, M)."""
    md = c['md']
    f_e0_md = f_e0[..., I_MD].unsqueeze(-2)                                    # (..., 1, E)
    base0 = _wdot(f_e0, th_e * _NOT_MD).unsqueeze(-2)                          # (..., 1, E)
    r0 = base0 + md[:, None] * f_e0_md                                         # (..., M, E)
    log_p_l0 = torch.log_softmax(r0, dim=-1)
    log_mu = info.log_normalize(log_p_l0.transpose(-1, -2) + _lead(c['log_p0_md'], 1),
                                dim=-1)                                        # (..., E, M)
    return log_p_l0, log_mu


def _level1(t: SceneTensors, th_e: torch.Tensor, th_o: torch.Tensor, cfg: GameConfig
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Steps 2-3 of `play`: next-move prediction p_LC, virtual front risk vf (E, M, O) and the
    part of the object's reward without the thwf slot (E, O), which `_response` (step 4)
    completes. Row e of every output depends on row e of the scene tensors alone (no sum over
    ego candidates), so a subset of rows gives the same numbers as the whole lattice."""
    c = cfg._consts
    md = c['md']
    if t.feature_scales != cfg.feature_scales:
        raise ConfigError(f'the scene tensors were normalised with feature_scales = '
                          f'{t.feature_scales!r}, the game config asks for '
                          f'{cfg.feature_scales!r}; rebuild them with to_tensors(..., '
                          f'feature_scales={cfg.feature_scales!r}).')
    # 2. diff = th_thwf df + th_thwb rear + theta_md md_next (theta_md: the bin m, or
    #    theta_E[md] under next_md_weight = 'own'); p(LC) = Phi(diff / sigma) (gaussian) or
    #    clip((1 + diff / sigma) / 2, 0, 1) (linear: p_LC - p_LK = diff / sigma, printed eq.).
    base_next = _coef(th_e, I_THWF, 2) * t.next_front \
        + _coef(th_e, I_THWB, 2) * t.next_rear                                      # (E, O)
    n_md = md.shape[0]
    if cfg.next_md_weight == 'belief':
        diff = base_next.unsqueeze(-2) + md[:, None] * t.next_md.unsqueeze(-2)      # (E, M, O)
    else:
        diff = (base_next + _coef(th_e, I_MD, 2) * t.next_md).unsqueeze(-2)
        diff = diff.expand(*diff.shape[:-2], n_md, diff.shape[-1])
    if cfg.next_move == 'gaussian':
        p_lc = torch.special.ndtr(diff / cfg.sigma_next)
    else:
        p_lc = torch.clamp(0.5 * (1.0 + diff / cfg.sigma_next), 0.0, 1.0)

    # 3. the virtual front risk (sec 3-2), per sample t of the horizon:
    #    headway: exp(-((1 - p) THW_O + p THW'_O));  risk: (1 - p) e^-THW_O + p e^-THW'_O;
    #    missing_leader 'none': a sample without a real leader in range has no leader term,
    #    p e^-THW'_O (under 'cap' the missing leader sits at the headway cap). Normalised by
    #    the thwf_risk scale (thwf_feature 'normalised') or not ('raw').
    if cfg.virtual_mix == 'headway' and cfg.missing_leader == 'cap':
        vf = _grouped_virtual_front(p_lc, t)
    else:
        r = _reading_tensors(t, cfg)
        if cfg.virtual_mix == 'headway':
            vf = _VirtualFront.apply(p_lc, r['neg_thw_led'], t.neg_thw_delta) \
                + p_lc * r['risk_virt_free'].unsqueeze(-2)
        else:
            r_lead = r['risk_lead'] if cfg.missing_leader == 'cap' else r['risk_lead_led']
            vf = r_lead.unsqueeze(-2) + p_lc * (r['risk_virt'] - r_lead).unsqueeze(-2)
    if cfg.thwf_feature == 'normalised':
        vf = vf * t.inv_scale_thwf

    # the part of R_O without the thwf slot (step 4 adds theta_thwf[q] times the virtual front)
    base_o = _wdot(t.f_o, th_o * _NOT_THWF)                                     # (E, O)
    return p_lc, vf, base_o


@dataclass(frozen=True)
class _Response:
    """Step 4 and the (E, M, Q, O) part of step 5 (`_response`)."""

    log_p_l1: torch.Tensor            # (E, M, Q, O)
    p_l1: torch.Tensor | None         # (E, M, Q, O) exp(log_p_l1), None when nothing read it
    log_p_obj_md: torch.Tensor        # (E, M, O) log sum_q P0(q) P_L1
    inquiry_md: torch.Tensor | None   # (E, M) I_m, None when the game has no inquiry
    benef_md: torch.Tensor | None     # (E, M) sum_q P0 sum_o P_L1 R_O, None without R_benef
    r_o: torch.Tensor                 # (E, M, Q, O) R_O


def _response(base_o: torch.Tensor, vf: torch.Tensor, cfg: GameConfig, inquiry: bool = True,
              benef: bool = True, c: dict[str, torch.Tensor] | None = None) -> _Response:
    """Steps 4-5 on the level-1 tensors: the object's reward R_O = theta_O (thwf slot ->
    theta_thwf[q]) . F_O with the virtual thwf feature (sec 3-2), log P_L1 = log_softmax over
    its candidates, the marginal over theta_THWF, the inquiry's information I_m (eq:sc
    info-inqui) and R_benef's inner sums. Row by row over the leading axes (a block of rows
    gives those rows' numbers). inquiry / benef False skip those utilities whatever cfg says.
    c: the constants (cfg's; `play_batch`: with a prior per scene, (S, Q))."""
    c = cfg._consts if c is None else c
    r_o = base_o.unsqueeze(-2).unsqueeze(-2) + c['thwf'][:, None] * vf.unsqueeze(-2)  # (E,M,Q,O)
    log_p_l1 = torch.log_softmax(r_o, dim=-1)
    inquiry, benef = inquiry and cfg.use_inquiry, benef and cfg.use_benef
    p_l1 = torch.exp(log_p_l1) if inquiry or benef else None
    log_p_obj_md = torch.logsumexp(log_p_l1 + _lead(c['log_p0_thwf'], 2)[..., None],
                                   dim=-2)                                      # (E, M, O)
    inq_md = None
    if inquiry:
        # P_L1 = exp(log P_L1) is shared with R_benef where no gradient is taken (with one,
        # the two exponentials keep autograd's graph, and so its gradients, as they were)
        inq_md = inquiry_md(log_p_l1, log_p_obj_md, c['p0_thwf'], cfg.inquiry_mode,
                            None if log_p_l1.requires_grad else p_l1)
    benef_md = None
    if p_l1 is not None and benef:
        benef_md = _wdot((p_l1 * r_o).sum(-1), c['p0_thwf'])                     # (E, M)
    return _Response(log_p_l1, p_l1, log_p_obj_md, inq_md, benef_md, r_o)


L1_ROWS = 64   # (scene, ego) rows per block of the level-1 response with a gradient


class _Level1Response(torch.autograd.Function):
    """`_response` with a hand-written backward, for the games that take a gradient
    (calibration): outputs log P_L1 (not differentiable), log P(o | e, m), I_m and R_benef's
    inner sums (zeros where the game has none).

    Autograd would keep about ten (S, E, M, Q, O) tensors of a calibration batch (1 M float64
    each for 35 scenes) and pass over each again in the backward. Here the forward runs
    `_response` in blocks of L1_ROWS (scene, ego) rows and keeps log P_L1 and, per block, P_L1
    and R_O (where the game formed them); the backward forms the gradient block by block:
      with L = log P_L1 (softmax over o per (e, m, q)), lpm = log sum_q P0 P_L1,
      w = P0 P_L1 / e^lpm (logsumexp's derivative), KL_q = sum_o P_L1 (L - lpm),
      dlpm -> gL += w g_lpm;  I_m = sum_q P0 max(KL_q, 0) -> a_q = g_I P0 [KL_q >= 0],
      gL += a_q P_L1 (L - lpm + 1) and g_lpm -= sum_q a_q P_L1;  R_benef = sum_q P0 sum_o P_L1 R_O
      -> gL += b_q P_L1 R_O, gR += b_q P_L1 (b_q = g_benef P0); the softmax: gR += gL - P_L1
      sum_o gL; then g_base = sum_{m, q} gR, g_vf = sum_q theta_thwf[q] gR.
    Only inquiry_mode 'mi' (the default) is written out; `play` takes the autograd path for
    the others. test_level1_response.py checks the gradients with gradcheck and against
    autograd's; bench/bench_epoch.py measures the epoch (docs/performance.md)."""

    @staticmethod
    def forward(ctx: Any, base_o: torch.Tensor, vf: torch.Tensor, cfg: GameConfig
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        n_m, n_o = vf.shape[-2:]
        n_q = cfg._consts['thwf'].shape[0]
        lead = vf.shape[:-2]
        bo, v = base_o.reshape(-1, n_o), vf.reshape(-1, n_m, n_o)
        n = bo.shape[0]
        log_p_l1 = torch.empty((n, n_m, n_q, n_o), dtype=DTYPE)
        lpm = torch.empty((n, n_m, n_o), dtype=DTYPE)
        inq = torch.zeros((n, n_m), dtype=DTYPE)
        ben = torch.zeros((n, n_m), dtype=DTYPE)
        blocks = []
        for s in range(0, n, L1_ROWS):
            k = slice(s, s + L1_ROWS)
            out = _response(bo[k], v[k], cfg)
            log_p_l1[k] = out.log_p_l1
            lpm[k] = out.log_p_obj_md
            if out.inquiry_md is not None:
                inq[k] = out.inquiry_md
            if out.benef_md is not None:
                ben[k] = out.benef_md
            # what the backward reads besides log P_L1, block by block (P_L1 and R_O where the
            # forward formed them): intermediates, so kept on ctx
            blocks.append((out.p_l1, out.r_o if cfg.use_benef else None))
        ctx.save_for_backward(bo, v, log_p_l1, lpm)
        ctx.blocks = blocks
        ctx.cfg = cfg
        ctx.shapes = (base_o.shape, vf.shape)
        log_p_l1 = log_p_l1.reshape(*lead, n_m, n_q, n_o)
        ctx.mark_non_differentiable(log_p_l1)
        ctx.set_materialize_grads(False)     # no (S, E, M, Q, O) zeros for log P_L1's gradient
        return (log_p_l1, lpm.reshape(*lead, n_m, n_o), inq.reshape(*lead, n_m),
                ben.reshape(*lead, n_m))

    @staticmethod
    def backward(ctx: Any, _g_l1: torch.Tensor | None, g_lpm: torch.Tensor | None,
                 g_inq: torch.Tensor | None, g_ben: torch.Tensor | None
                 ) -> tuple[torch.Tensor, torch.Tensor, None]:
        bo, v, log_p_l1, log_p_obj_md = ctx.saved_tensors
        cfg: GameConfig = ctx.cfg
        c = cfg._consts
        n = bo.shape[0]
        n_m, n_o = v.shape[-2:]
        # an output that nothing downstream used has no gradient (None): zeros
        g_lpm = torch.zeros((n, n_m, n_o), dtype=DTYPE) if g_lpm is None \
            else g_lpm.reshape(n, n_m, n_o)
        g_inq = torch.zeros((n, n_m), dtype=DTYPE) if g_inq is None else g_inq.reshape(n, n_m)
        g_ben = torch.zeros((n, n_m), dtype=DTYPE) if g_ben is None else g_ben.reshape(n, n_m)
        thwf, p0, log_p0 = c['thwf'][:, None], c['p0_thwf'], c['log_p0_thwf'][:, None]
        g_bo, g_v = torch.empty_like(bo), torch.empty_like(v)
        for (p, r_o), s in zip(ctx.blocks, range(0, n, L1_ROWS), strict=True):
            k = slice(s, s + L1_ROWS)
            log_p = log_p_l1[k]
            if p is None:
                p = torch.exp(log_p)                                              # (k, M, Q, O)
            lpm = log_p_obj_md[k].unsqueeze(-2)                                   # (k, M, 1, O)
            glpm = g_lpm[k].unsqueeze(-2)
            # h: the gradient w.r.t. L of the inquiry and R_benef, divided by P_L1
            h = None
            if cfg.use_inquiry:
                # L - lpm is finite: log P_L1 is the log_softmax of a finite R_O, so the KL's
                # zero-mass mask (info.kl) selects nothing here
                diff = log_p - lpm
                a = g_inq[k].unsqueeze(-1) * p0 * ((p * diff).sum(-1) >= 0)       # (k, M, Q)
                a4 = a.unsqueeze(-1)
                glpm = glpm - (a4 * p).sum(-2, keepdim=True)
                h = torch.addcmul(a4, a4, diff)                                   # a (L - lpm + 1)
            b4 = None
            if r_o is not None:
                b4 = (g_ben[k].unsqueeze(-1) * p0).unsqueeze(-1)                  # (k, M, Q, 1)
                h = b4 * r_o if h is None else torch.addcmul(h, b4, r_o)
            # logsumexp's derivative w = P0 P_L1 / e^lpm, formed as e^(L + log P0 - lpm): lpm
            # can be below -709, where e^-lpm alone overflows
            g_l = glpm * torch.exp(log_p + log_p0 - lpm)
            if h is not None:
                g_l.addcmul_(p, h)
            g_r = torch.addcmul(g_l, p, g_l.sum(-1, keepdim=True), value=-1.0)    # the softmax
            if b4 is not None:
                g_r.addcmul_(b4, p)
            g_bo[k] = g_r.sum((1, 2))
            g_v[k] = (g_r * thwf).sum(2)
        return g_bo.reshape(ctx.shapes[0]), g_v.reshape(ctx.shapes[1]), None


def _reading_tensors(t: SceneTensors, cfg: GameConfig) -> dict[str, torch.Tensor]:
    """READING_FIELDS of `t`, ConfigError when they were not built (to_tensors for_game)."""
    out = {k: getattr(t, k) for k in READING_FIELDS}
    if any(v is None for v in out.values()):
        raise ConfigError(f'the scene tensors were built for the reading virtual_mix = '
                          f"'headway', missing_leader = 'cap' only; the game config asks for "
                          f'virtual_mix = {cfg.virtual_mix!r}, missing_leader = '
                          f'{cfg.missing_leader!r}: rebuild them with to_tensors(..., '
                          'for_game=this config) or for_game=None.')
    return out


def play(t: SceneTensors, w: Weights, cfg: GameConfig) -> GameResult:
    """Play the level-2 communicative game of one scene for weights `w` (paper 3-1 .. 3-4).

    Fully vectorised, differentiable w.r.t. the weights (call under torch.inference_mode() when
    no gradient is needed). `t` is one scene (shapes as in the module doc) or a batch of scenes
    of one lattice size made by `stack_tensors` (a leading scene axis S on every tensor and on
    every field of the result): the equations are written once, over the trailing axes, so the
    batched calibration and the single-scene planner compute the same numbers. Steps (numbers as
    in docs/core.md):
      1 level-0 decoder and the object's posterior over theta_md            eq:probs, sec 3-1
      2 ego's next-horizon lane-change probability (Gaussian approx.)       sec 3-2
      3 virtual front-risk feature of the object                             sec 3-2
      4 level-1 object response for every (zeta_E, theta_md, theta_THWF)     sec 3-2
      5 level-2 utilities R_SI, R_pride, R_inquiry, R_benef                  eq:thetaF, sec 3-4
      6 level-2 choice distribution                                          eq:probs-e
      7 the object's response marginal over the beliefs (demo likelihood)
    """
    th_e, th_o = _played_weights(w)
    return _play(t, th_e, th_o, w.theta_sc, cfg, cfg._consts)


def _play(t: SceneTensors, th_e: torch.Tensor, th_o: torch.Tensor, theta_sc: torch.Tensor,
          cfg: GameConfig, c: dict[str, torch.Tensor]) -> GameResult:
    """`play` on effective weights th_e, th_o (9,) and theta_sc (4,) with the constants c of
    cfg, or (`play_batch`, no gradient) on a batch with one set of them per scene: th_e, th_o
    (S, 9), theta_sc (S, 4), the priors of c (S, M) and (S, Q)."""
    log_p_l0, log_mu = _level0(t.f_e0, th_e, c)                          # (M, E), (E, M)
    mu = torch.exp(log_mu)
    p_lc, vf, base_o = _level1(t, th_e, th_o, cfg)
    # 4. level-1 response (and step 5's sums over its (E, M, Q, O) tensors); with a gradient,
    #    the blocked form with its own backward (the same forward), written out for the
    #    default inquiry ('mi') or none
    if (base_o.requires_grad or vf.requires_grad) \
            and (cfg.inquiry_mode == 'mi' or not cfg.use_inquiry):
        log_p_l1, log_p_obj_md, inq_md, r_benef_md = _Level1Response.apply(base_o, vf, cfg)
    else:
        out = _response(base_o, vf, cfg, c=c)
        log_p_l1, log_p_obj_md = out.log_p_l1, out.log_p_obj_md
        inq_md, r_benef_md = out.inquiry_md, out.benef_md
    p_obj_md = torch.exp(log_p_obj_md)
    p_obj = (mu.unsqueeze(-1) * p_obj_md).sum(-2)                               # (E, O)
    log_p_obj = torch.logsumexp(log_mu.unsqueeze(-1) + log_p_obj_md, dim=-2)    # (E, O)

    # 5. level-2 utilities, expected over mu(theta_md | zeta_E) (eq:thetaF).
    e_f_e = (p_obj.unsqueeze(-1) * t.f_e).sum(-2)                               # (E, 9)
    functional = e_f_e * _lead(th_e, 1)
    cols = []
    # R_SI = sum_m mu sum_q P0 sum_o P_L1 theta_E . F_E = sum_o P(o | e) theta_E . F_E
    cols.append(functional.sum(-1) if cfg.use_si else None)
    # R_pride = e^{E[C_EX]} (1 - e^{-KL(mu || P0)})  (eq:sc pride)
    kl_md = info.kl(log_mu, _lead(c['log_p0_md'], 1), dim=-1)                   # (E,)
    one = torch.ones((), dtype=DTYPE)
    a_ex = torch.exp((p_obj * t.c_ex).sum(-1)) if cfg.expression_affordance else one
    cols.append(a_ex * -torch.expm1(-kl_md) if cfg.use_pride else None)
    # R_inquiry = e^{E[C_LI]} sum_m mu I_m  (eq:sc inqui, eq:sc info-inqui)
    a_li = torch.exp((p_obj * t.c_li).sum(-1)) if cfg.listening_affordance else one
    if cfg.use_inquiry:
        cols.append(a_li * (mu * inq_md).sum(-1))
    else:
        inq_md = torch.zeros_like(mu)
        cols.append(None)
    # R_benef = sum_m mu sum_q P0 sum_o P_L1 R_O  (altruism: the object's functional reward)
    if cfg.use_benef:
        cols.append((mu * r_benef_md).sum(-1))
    else:
        cols.append(None)
    zero = torch.zeros(kl_md.shape, dtype=DTYPE)
    big_f = torch.stack([zero if x is None else x for x in cols], dim=-1)      # (E, 4)

    # 6. P(zeta_E | x0) ∝ exp(theta_sc . F)  (eq:probs-e)
    log_p_ego = ego_log_probs(big_f, theta_sc)

    return GameResult(
        log_p_l0=log_p_l0, log_mu_md=log_mu, p_lc=p_lc, vf=vf, log_p_l1=log_p_l1,
        log_p_obj_given_ego_md=log_p_obj_md, log_p_obj_given_ego=log_p_obj, F=big_f,
        log_p_ego=log_p_ego, functional=functional, kl_md=kl_md, inquiry_md=inq_md,
        affordance_ex=a_ex.expand(kl_md.shape), affordance_li=a_li.expand(kl_md.shape),
        log_p0_md=c['log_p0_md'], log_p0_thwf=c['log_p0_thwf'])


PRIOR_FIELDS = ('prior_md', 'prior_thwf')


def batch_key(cfg: GameConfig) -> tuple[Any, ...]:
    """What the games of a batch (`play_batch`) must share: every GameConfig setting but the
    two priors (bins, switches, readings)."""
    return tuple(getattr(cfg, f.name) for f in dataclasses.fields(cfg)
                 if f.name not in PRIOR_FIELDS)


def _batch_params(weights: Sequence[Weights], cfgs: Sequence[GameConfig]
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """th_e, th_o (S, 9) effective weights, theta_sc (S, 4), and the constants of cfgs[0] with
    each scene's priors (S, M), (S, Q), for a batch of games (ConfigError when the configs
    differ in more than their priors)."""
    if not weights or len(weights) != len(cfgs):
        raise ConfigError(f'a batch of games needs one Weights and one GameConfig per scene, '
                          f'got {len(weights)} and {len(cfgs)}.')
    key = batch_key(cfgs[0])
    if any(batch_key(g) != key for g in cfgs[1:]):
        raise ConfigError('a batch of games must share every game setting but the priors; '
                          'group the scenes by core.game.batch_key.')
    played = [_played_weights(w) for w in weights]
    c = dict(cfgs[0]._consts)
    for name in ('p0_md', 'log_p0_md', 'p0_thwf', 'log_p0_thwf'):
        c[name] = torch.stack([g._consts[name] for g in cfgs])
    return (torch.stack([e for e, _ in played]), torch.stack([o for _, o in played]),
            torch.stack([w.theta_sc for w in weights]), c)


def play_batch(t: SceneTensors, weights: Sequence[Weights], cfgs: Sequence[GameConfig]
               ) -> GameResult:
    """`play` on a batch of scenes (`stack_tensors`), each with its own weights and priors:
    scene s is played with weights[s] and cfgs[s] (configs that differ in their priors only,
    `batch_key`), the same equations over the trailing axes. Without a gradient (runs under
    torch.inference_mode); `GameResult.at(s)` is scene s's result: equal to `play` on that scene
    to rounding (the batched products and reductions may round differently in the last bits).
    The closed loop's batch of episodes (core/batch_sim.py) plays its step through it."""
    n = int(t.f_e.shape[0]) if t.f_e.ndim == 4 else -1
    if n != len(weights):
        raise SceneError(f'play_batch: {len(weights)} weights for a batch of {n} scenes '
                         '(stack_tensors makes the batch).')
    with torch.inference_mode():
        th_e, th_o, sc, c = _batch_params(weights, cfgs)
        return _play(t, th_e, th_o, sc, cfgs[0], c)


def stack_tensors(scenes: Sequence[SceneTensors]) -> SceneTensors:
    """A batch of scenes of one lattice size (E, O, T): every tensor gets a leading scene axis.

    `play` on the batch gives, scene by scene, the numbers `play` gives on each scene (the
    equations act on the trailing axes). inv_scale_thwf becomes an (S, 1, 1, 1) tensor.
    Raises SceneError when the scenes' lattice sizes differ (group them with `group_by_shape`).
    """
    if not scenes:
        raise SceneError('stack_tensors: no scenes to stack.')
    shapes = {_shape_key(s) for s in scenes}
    if len(shapes) != 1:
        raise SceneError(f'stack_tensors: scenes of different lattice sizes {sorted(shapes)}; '
                         'group them by size first (game.group_by_shape).')
    fields: tuple[str, ...] = ('f_e0', 'f_e', 'f_o', 'neg_thw_lead', 'neg_thw_delta',
                               'next_front', 'next_rear', 'next_md', 'c_ex', 'c_li')
    built = {s.neg_thw_led is not None for s in scenes}
    if len(built) != 1:
        raise SceneError('stack_tensors: some scenes were built without the reading tensors '
                         '(to_tensors for_game), others with them; build them alike.')
    if built.pop():
        fields += READING_FIELDS
    modes = {s.feature_scales for s in scenes}
    if len(modes) != 1:
        raise SceneError(f'stack_tensors: scenes normalised with different feature_scales '
                         f'{sorted(modes)}.')
    with torch.inference_mode(False):
        kw: dict[str, Any] = dict.fromkeys(READING_FIELDS)
        kw.update({k: torch.stack([getattr(s, k) for s in scenes]) for k in fields})
        kw['inv_scale_thwf'] = torch.tensor([float(s.inv_scale_thwf) for s in scenes],
                                            dtype=DTYPE).reshape(-1, 1, 1, 1)
        kw['feature_scales'] = modes.pop()
        kw['obj_groups'] = groups = _common_groups([s.obj_groups for s in scenes])
        if groups is not None:
            kw['grouped_thw'] = (kw['neg_thw_lead'].index_select(-2, groups[0]),
                                 kw['neg_thw_delta'].index_select(-2, groups[0]))
    return SceneTensors(**kw)


def _common_groups(groups: Sequence[tuple[torch.Tensor, torch.Tensor] | None]
                   ) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The groups of object candidates that hold in every scene of a batch: two candidates
    share a group iff they share one in each scene (the common refinement of the scenes'
    partitions), so the columns the virtual front reads are bitwise equal within a group in
    every scene. None when a scene has no groups or the refinement keeps every candidate."""
    if not groups or any(g is None for g in groups):
        return None
    labels = np.stack([g[1].numpy() for g in groups if g is not None], axis=1)   # (O, S)
    _, first, inverse = np.unique(labels, axis=0, return_index=True, return_inverse=True)
    if len(first) == labels.shape[0]:
        return None
    return (torch.as_tensor(first, dtype=torch.int64),
            torch.as_tensor(inverse.reshape(-1), dtype=torch.int64))


def _shape_key(t: SceneTensors) -> tuple[int, int, int]:
    return (int(t.neg_thw_lead.shape[-3]), int(t.neg_thw_lead.shape[-2]),
            int(t.neg_thw_lead.shape[-1]))


def group_by_shape(scenes: Sequence[SceneTensors]) -> list[list[int]]:
    """Indices of `scenes` grouped by lattice size (E, O, T), in order of first appearance."""
    groups: dict[tuple[int, int, int], list[int]] = {}
    for i, s in enumerate(scenes):
        groups.setdefault(_shape_key(s), []).append(i)
    return list(groups.values())


# --------------------------------------------------------------------------------------------
# prejudice (the ego's listening: belief over theta_THWF after the object's actual motion)

def _posterior_thwf(log_mu_e: torch.Tensor, log_p_l1_e: torch.Tensor,
                    log_p0_thwf: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """log post(q | o) ∝ log P0(q) + log sum_m mu(m | e*) P_L1(o | e*, m, q) for every object
    candidate o, (O, Q), and its KL to the prior (O,) (eq:preju / eq:obj_clar).
    log_mu_e (M,), log_p_l1_e (M, Q, O) of the ego action e*."""
    log_lik = torch.logsumexp(log_mu_e[:, None, None] + log_p_l1_e, dim=0)   # (Q, O)
    log_post = info.log_normalize(log_lik.T + log_p0_thwf, dim=-1)          # (O, Q)
    return log_post, info.kl(log_post, log_p0_thwf, dim=-1)


def observed_posteriors(t: SceneTensors, f_e0: torch.Tensor, ego_index: int, row: int,
                        obj_index: int, w: Weights, cfg: GameConfig
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The two beliefs after observed motion (the belief update), from the rows it needs.

    mu(theta_md | zeta_E*) needs the level-0 decoder over every ego candidate (f_e0 (E, 9),
    normalised, with zeta_E* = ego_index); the posterior over theta_THWF after zeta_O*
    (obj_index) needs the level-1 response of zeta_E* alone: `t` may hold any subset of ego rows
    (row `row` of it is zeta_E*), since steps 2-4 of `play` act row by row. The same equations
    as `play` + `prejudice` (the same functions), on 1/E of the level-1 work.
    Returns log mu(. | zeta_E*) (M,), log P(theta_THWF | zeta_O*, zeta_E*) (Q,) and the
    prejudice KL (): equal to play + prejudice on the whole lattice.
    """
    n_e = int(f_e0.shape[-2])
    if not 0 <= ego_index < n_e:
        raise SceneError(f'ego_index {ego_index} outside the {n_e} ego candidates.')
    if not 0 <= row < t.n_ego:
        raise SceneError(f'row {row} outside the {t.n_ego} rows of the scene tensors.')
    if not 0 <= obj_index < t.n_obj:
        raise SceneError(f'obj_index {obj_index} outside the {t.n_obj} object candidates.')
    c = cfg._consts
    th_e, th_o = _played_weights(w)
    _, log_mu = _level0(f_e0, th_e, c)                                        # (E, M)
    _, vf, base_o = _level1(t, th_e, th_o, cfg)
    log_p_l1 = _response(base_o, vf, cfg, inquiry=False, benef=False).log_p_l1  # (E', M, Q, O)
    log_post, kls = _posterior_thwf(log_mu[ego_index], log_p_l1[row], c['log_p0_thwf'])
    return log_mu[ego_index], log_post[obj_index], kls[obj_index]


def observed_posteriors_batch(t: SceneTensors, f_e0: torch.Tensor, ego_index: Sequence[int],
                              obj_index: Sequence[int], weights: Sequence[Weights],
                              cfgs: Sequence[GameConfig]
                              ) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """`observed_posteriors` of a batch of belief updates, each with its own weights and priors
    (as `play_batch`): t the stacked matched rows (S, 1, O, ...) of the scenes (row 0 of each is
    zeta_E*), f_e0 (S, E, 9) their level-0 features, ego_index / obj_index (S,) the matched
    candidates. Steps 1-4 run once for the batch; returns per scene what observed_posteriors
    returns (equal to it to rounding)."""
    n = len(weights)
    if int(f_e0.shape[0]) != n or len(ego_index) != n or len(obj_index) != n \
            or t.f_e.ndim != 4 or int(t.f_e.shape[0]) != n or t.n_ego != 1:
        raise SceneError(f'observed_posteriors_batch: {n} scenes need (S, E, 9) level-0 '
                         'features, S matched rows of one candidate each and S indices.')
    n_e, n_o = int(f_e0.shape[-2]), t.n_obj
    for e, o in zip(ego_index, obj_index):
        if not (0 <= e < n_e and 0 <= o < n_o):
            raise SceneError(f'observed_posteriors_batch: matched candidates ({e}, {o}) '
                             f'outside the {n_e} x {n_o} lattice.')
    with torch.inference_mode():
        th_e, th_o, _, c = _batch_params(weights, cfgs)
        _, log_mu = _level0(f_e0, th_e, c)                                    # (S, E, M)
        _, vf, base_o = _level1(t, th_e, th_o, cfgs[0])
        log_p_l1 = _response(base_o, vf, cfgs[0], inquiry=False, benef=False,
                             c=c).log_p_l1                                    # (S, 1, M, Q, O)
        out = []
        for s in range(n):
            log_post, kls = _posterior_thwf(log_mu[s, ego_index[s]], log_p_l1[s, 0],
                                            c['log_p0_thwf'][s])
            out.append((log_mu[s, ego_index[s]], log_post[obj_index[s]], kls[obj_index[s]]))
    return out


def prejudice(result: GameResult, ego_index: int,
              obj_index: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Ego posterior over theta_THWF after seeing object action zeta_O* for ego action zeta_E*,
    and its KL to the prior: the prejudice (eq:preju, approximated as eq:obj_clar).

    log post(q) ∝ log P0(q) + log sum_m mu(m | e*) P_L1(o* | e*, m, q).
    obj_index None: for every object candidate, shapes (O, Q) and (O,); else (Q,) and ().
    """
    n_e = result.log_mu_md.shape[0]
    if not 0 <= ego_index < n_e:
        raise SceneError(f'ego_index {ego_index} outside the {n_e} ego candidates.')
    log_post, kls = _posterior_thwf(result.log_mu_md[ego_index], result.log_p_l1[ego_index],
                                    result.log_p0_thwf)
    if obj_index is None:
        return log_post, kls
    n_o = log_post.shape[0]
    if not 0 <= obj_index < n_o:
        raise SceneError(f'obj_index {obj_index} outside the {n_o} object candidates.')
    return log_post[obj_index], kls[obj_index]


def prejudice_md(result: GameResult, ego_index: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-theta_md prejudice: log post_m(q | o, e*) ∝ log P0(q) + log P_L1(o | e*, m, q) and
    KL(post_m || P0), shapes (M, O, Q) and (M, O). With the MI inquiry, the appendix identity
    (eq:in as clar) holds exactly: sum_o P(o | e*, m) KL_m(o) = I_m(e*)."""
    n_e = result.log_mu_md.shape[0]
    if not 0 <= ego_index < n_e:
        raise SceneError(f'ego_index {ego_index} outside the {n_e} ego candidates.')
    lp = result.log_p_l1[ego_index].transpose(1, 2)                          # (M, O, Q)
    log_post = info.log_normalize(lp + result.log_p0_thwf, dim=-1)
    return log_post, info.kl(log_post, result.log_p0_thwf, dim=-1)
