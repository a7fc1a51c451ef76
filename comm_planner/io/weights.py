"""Weights files: the calibrated (or default) driver model the planner loads (docs/design.md).

A weights file is YAML with these top-level keys (all required, no others):

    format:      comm_planner.weights/1
    model:       one of MODELS (mirl, cmirl, the ablations, or 'default')
    description: free text: where the values come from
    theta_e:     ego functional weights, feature name -> value (the nine FEATURE_NAMES)
    theta_o:     object functional weights, feature name -> value
    theta_sc:    social-compatibility weights: si, pride, inquiry, benef (eq:probs-e)
    scales:      per-feature normalisation scale (> 0) the weights were calibrated with
    game:        game settings (prior name and the utility / affordance / inquiry switches)
    lattice:     lattice settings (mapping; empty = the core defaults)
    features:    feature settings (mapping; empty = the core defaults)
    provenance:  where the weights come from: bags, pairs, split, seed, command, created
    log:         per-iteration log-likelihood summary of each calibration stage

Symbols: theta_e = theta_E, theta_o = theta_O (paper 3-1-L_0, the nine functional weights, the
stored values are the raw calibrated ones; the fixed weights collision = -10 and the caps on
thwf_risk / social_impact are applied by core.game.effective_weights when the game is played),
theta_sc = theta_sc (sec 3-3, eq:probs-e). Nothing here imports torch: the planner node loads
weights without the calibration stack.

Saving is atomic (a temporary file in the same folder, then os.replace), so a crashed run never
leaves a half-written weights file behind.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from comm_planner.core.features import FEATURE_NAMES
from comm_planner.core.readings import LEGACY_READING, READINGS
from comm_planner.core.names import NAMED_PRIORS, SC_NAMES
from comm_planner.errors import WeightsError
from comm_planner.io.files import atomic_write_text

FORMAT = 'comm_planner.weights/1'
OLDER_FORMATS = ('comm_planner.weights/0',)
MODELS = ('default', 'mirl', 'mirl_no_md', 'cmirl', 'no_pride', 'no_inquiry', 'minkl',
          'maxkl', 'no_expression', 'no_listening')
PRIOR_NAMES = NAMED_PRIORS
# game settings a weights file may carry (core.game.GameConfig switches, by name)
GAME_BOOL_KEYS = ('use_si', 'use_pride', 'use_inquiry', 'use_benef',
                  'expression_affordance', 'listening_affordance')
READING_KEYS = tuple(READINGS)
GAME_KEYS = ('prior', 'prior_md', 'prior_thwf', 'inquiry_mode', 'sigma_next') + GAME_BOOL_KEYS \
    + READING_KEYS
INQUIRY_MODES = ('mi', 'minkl', 'maxkl')
# Magnitudes that keep the game finite: a utility is a sum of theta * f / scale over features
# whose raw sums stay below ~1e6, so |theta| <= 1e6 and scales in [1e-6, 1e6] keep every
# utility below ~1e18, far inside float64 (a weight of 1e308 overflows to inf and the choice
# probabilities to NaN). Calibrated weights are O(0.01 .. 100), dataset scales O(0.1 .. 1000).
MAX_WEIGHT = 1e6
SCALE_RANGE = (1e-6, 1e6)
TOP_KEYS = ('format', 'model', 'description', 'theta_e', 'theta_o', 'theta_sc', 'scales',
            'game', 'lattice', 'features', 'provenance', 'log')


@dataclass(frozen=True)
class WeightsFile:
    """The content of one weights file (validated). Maps are name -> float."""

    model: str
    theta_e: dict[str, float]
    theta_o: dict[str, float]
    theta_sc: dict[str, float]
    scales: dict[str, float]
    game: dict[str, Any] = field(default_factory=dict)
    lattice: dict[str, Any] = field(default_factory=dict)
    features: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    log: dict[str, Any] = field(default_factory=dict)
    description: str = ''

    def __post_init__(self) -> None:
        _validate_content(self, '<WeightsFile>')

    # ---- arrays in the core's order ---------------------------------------------------------
    @property
    def theta_e_array(self) -> np.ndarray:
        """(9,) float64 in FEATURE_NAMES order."""
        return np.array([self.theta_e[k] for k in FEATURE_NAMES], dtype=np.float64)

    @property
    def theta_o_array(self) -> np.ndarray:
        return np.array([self.theta_o[k] for k in FEATURE_NAMES], dtype=np.float64)

    @property
    def theta_sc_array(self) -> np.ndarray:
        """(4,) float64 in SC_NAMES order (si, pride, inquiry, benef)."""
        return np.array([self.theta_sc[k] for k in SC_NAMES], dtype=np.float64)

    @property
    def scales_array(self) -> np.ndarray:
        return np.array([self.scales[k] for k in FEATURE_NAMES], dtype=np.float64)

    @classmethod
    def from_arrays(cls, model: str, theta_e: Iterable[float], theta_o: Iterable[float],
                    theta_sc: Iterable[float], scales: Iterable[float], **kwargs: Any
                    ) -> WeightsFile:
        """Build from arrays in FEATURE_NAMES / SC_NAMES order (calibration's output)."""
        def named(names: tuple[str, ...], values: Iterable[float], what: str) -> dict[str, float]:
            vals = [float(v) for v in np.asarray(list(values), dtype=np.float64).ravel()]
            if len(vals) != len(names):
                raise WeightsError(f'{what}: expected {len(names)} values ({", ".join(names)}), '
                                   f'got {len(vals)}.')
            return dict(zip(names, vals, strict=True))
        return cls(model=model,
                   theta_e=named(FEATURE_NAMES, theta_e, 'theta_e'),
                   theta_o=named(FEATURE_NAMES, theta_o, 'theta_o'),
                   theta_sc=named(SC_NAMES, theta_sc, 'theta_sc'),
                   scales=named(FEATURE_NAMES, scales, 'scales'), **kwargs)

    def to_mapping(self) -> dict[str, Any]:
        """Plain mapping in the file's key order (format first)."""
        return {
            'format': FORMAT, 'model': self.model, 'description': self.description,
            'theta_e': dict(self.theta_e), 'theta_o': dict(self.theta_o),
            'theta_sc': dict(self.theta_sc), 'scales': dict(self.scales),
            'game': _plain(self.game), 'lattice': _plain(self.lattice),
            'features': _plain(self.features), 'provenance': _plain(self.provenance),
            'log': _plain(self.log),
        }


# ---- loading --------------------------------------------------------------------------------

def load_weights(path: str | Path, models: Iterable[str] | None = None) -> WeightsFile:
    """Read and validate a weights file.

    models: the model names the caller accepts (None = any of MODELS). Raises WeightsError for a
    missing file, a file that is not YAML or not a mapping, another format version, a model the
    caller cannot use, missing or extra keys, and non-finite or non-positive values.
    """
    p = Path(path)
    if not p.is_file():
        raise WeightsError(f'{p}: no such weights file. Give an existing file, or make one with '
                           '`comm-planner calibrate BAGS --out WEIGHTS.yaml` (the repo ships '
                           'config/default_weights.yaml).')
    try:
        data = yaml.safe_load(p.read_text(encoding='utf-8'))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise WeightsError(f'{p}: not a YAML file ({exc}); a weights file is YAML written by '
                           '`comm-planner calibrate`.') from exc
    if data is None:
        raise WeightsError(f'{p}: the file is empty; a weights file is YAML written by '
                           '`comm-planner calibrate` (the repo ships '
                           'config/default_weights.yaml).')
    wf = parse_weights(data, str(p))
    if models is not None:
        accepted = tuple(models)
        if wf.model not in accepted:
            raise WeightsError(f'{p}: weights of model {wf.model!r}, but this needs one of '
                               f'{", ".join(accepted)}; calibrate with --model '
                               f'{accepted[0]} or give another weights file.')
    return wf


def parse_weights(data: Any, where: str = '<weights>') -> WeightsFile:
    """Validate a parsed YAML mapping and build a WeightsFile (see load_weights)."""
    if not isinstance(data, Mapping):
        raise WeightsError(f'{where}: expected a YAML mapping with key format: {FORMAT}, got '
                           f'{type(data).__name__}.')
    fmt = data.get('format')
    if fmt != FORMAT:
        if fmt in OLDER_FORMATS:
            raise WeightsError(f'{where}: weights format {fmt!r} is older than {FORMAT!r}; '
                               're-run `comm-planner calibrate` to write the current format.')
        raise WeightsError(f'{where}: format is {fmt!r}, expected {FORMAT!r}; this is not a '
                           'comm_planner weights file (or one from a newer version).')
    missing = [k for k in TOP_KEYS if k not in data]
    extra = sorted(str(k) for k in data if k not in TOP_KEYS)
    if missing or extra:
        parts = []
        if missing:
            parts.append(f'missing key(s) {", ".join(missing)}')
        if extra:
            parts.append(f'unknown key(s) {", ".join(extra)}')
        raise WeightsError(f'{where}: {"; ".join(parts)}. Known keys: {", ".join(TOP_KEYS)}.')
    for key in ('theta_e', 'theta_o', 'theta_sc', 'scales', 'game', 'lattice', 'features',
                'provenance', 'log'):
        if data[key] is None:
            data = {**data, key: {}}
        if not isinstance(data[key], Mapping):
            raise WeightsError(f'{where}: {key} must be a mapping, got '
                               f'{type(data[key]).__name__}.')
    try:
        return WeightsFile(
            model=data['model'], description=str(data['description'] or ''),
            theta_e=_floats(data['theta_e'], FEATURE_NAMES, f'{where}: theta_e'),
            theta_o=_floats(data['theta_o'], FEATURE_NAMES, f'{where}: theta_o'),
            theta_sc=_floats(data['theta_sc'], SC_NAMES, f'{where}: theta_sc'),
            scales=_floats(data['scales'], FEATURE_NAMES, f'{where}: scales'),
            game=dict(data['game']), lattice=dict(data['lattice']),
            features=dict(data['features']), provenance=dict(data['provenance']),
            log=dict(data['log']))
    except WeightsError as exc:
        msg = str(exc)
        if msg.startswith('<WeightsFile>'):
            msg = where + msg[len('<WeightsFile>'):]
        raise WeightsError(msg) from None


def file_game_settings(wf: WeightsFile) -> dict[str, Any]:
    """A weights file's game settings as they apply: a file without the channel readings
    (written before they existed) was calibrated under the legacy reading, so it gets that one,
    not config/core.yaml's (core/readings.py LEGACY_READING)."""
    out = dict(wf.game)
    for k, v in LEGACY_READING.items():
        out.setdefault(k, v)
    return out


def _floats(m: Mapping[str, Any], names: tuple[str, ...], where: str) -> dict[str, float]:
    missing = [k for k in names if k not in m]
    extra = sorted(str(k) for k in m if k not in names)
    if missing or extra:
        parts = []
        if missing:
            parts.append(f'missing {", ".join(missing)}')
        if extra:
            parts.append(f'unknown {", ".join(extra)}')
        raise WeightsError(f'{where}: {"; ".join(parts)} (expected exactly {", ".join(names)}).')
    out = {}
    for k in names:
        v = m[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise WeightsError(f'{where}.{k}: expected a number, got {v!r}.')
        out[k] = float(v)
    return out


def _validate_content(wf: WeightsFile, where: str) -> None:
    if wf.model not in MODELS:
        raise WeightsError(f'{where}: unknown model {wf.model!r}; known: {", ".join(MODELS)}.')
    for what, names, m in (('theta_e', FEATURE_NAMES, wf.theta_e),
                           ('theta_o', FEATURE_NAMES, wf.theta_o),
                           ('theta_sc', SC_NAMES, wf.theta_sc),
                           ('scales', FEATURE_NAMES, wf.scales)):
        if set(m) != set(names):
            raise WeightsError(f'{where}: {what} must have exactly the keys {", ".join(names)}.')
        for k, v in m.items():
            if not math.isfinite(v):
                raise WeightsError(f'{where}: {what}.{k} is {v}; weights must be finite (a '
                                   'calibration that diverged? re-run it with fewer iterations '
                                   'or a smaller learning rate).')
            if what == 'scales' and not v > 0:
                raise WeightsError(f'{where}: scales.{k} is {v}; scales must be > 0.')
            if what == 'scales' and not SCALE_RANGE[0] <= v <= SCALE_RANGE[1]:
                raise WeightsError(f'{where}: scales.{k} is {v:g}, outside [{SCALE_RANGE[0]:g}, '
                                   f'{SCALE_RANGE[1]:g}], where the game stays finite; scales '
                                   'are the mean feature magnitudes of the calibration data '
                                   '(re-run `comm-planner calibrate`).')
            if what != 'scales' and abs(v) > MAX_WEIGHT:
                raise WeightsError(f'{where}: {what}.{k} is {v:g}; |weights| must be <= '
                                   f'{MAX_WEIGHT:g}, where the game stays finite (a calibration '
                                   'that diverged? re-run it with fewer iterations or a '
                                   'smaller learning rate).')
    unknown = sorted(set(wf.game) - set(GAME_KEYS))
    if unknown:
        raise WeightsError(f'{where}: game: unknown key(s) {", ".join(unknown)}; known: '
                           f'{", ".join(GAME_KEYS)}.')
    for k in ('prior', 'prior_md', 'prior_thwf'):
        if k in wf.game and wf.game[k] not in PRIOR_NAMES:
            raise WeightsError(f'{where}: game.{k} is {wf.game[k]!r}; known priors: '
                               f'{", ".join(PRIOR_NAMES)}.')
    if 'inquiry_mode' in wf.game and wf.game['inquiry_mode'] not in INQUIRY_MODES:
        raise WeightsError(f'{where}: game.inquiry_mode is {wf.game["inquiry_mode"]!r}; known: '
                           f'{", ".join(INQUIRY_MODES)}.')
    for k, allowed in READINGS.items():
        if k in wf.game and wf.game[k] not in allowed:
            raise WeightsError(f'{where}: game.{k} is {wf.game[k]!r}; known: '
                               f'{", ".join(allowed)} (docs/core.md, "Channel readings").')
    for k in GAME_BOOL_KEYS:
        if k in wf.game and not isinstance(wf.game[k], bool):
            raise WeightsError(f'{where}: game.{k} must be true or false, got {wf.game[k]!r}.')
    if 'sigma_next' in wf.game:
        s = wf.game['sigma_next']
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not (s > 0 and
                                                                          math.isfinite(s)):
            raise WeightsError(f'{where}: game.sigma_next must be a finite number > 0, got {s!r}.')
    _check_finite(wf.log, f'{where}: log')


def _check_finite(v: Any, where: str) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise WeightsError(f'{where} holds {v}; log-likelihoods must be finite.')
    if isinstance(v, Mapping):
        for k, x in v.items():
            _check_finite(x, f'{where}.{k}')
    elif isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            _check_finite(x, f'{where}[{i}]')


def _plain(v: Any) -> Any:
    """numpy scalars/arrays and tuples -> plain YAML types."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    return v


# ---- saving ---------------------------------------------------------------------------------

def save_weights(wf: WeightsFile, path: str | Path) -> Path:
    """Write `wf` to `path` atomically (temp file in the same folder + os.replace).

    The file is validated by re-parsing before it replaces anything, so what lands on disk always
    loads. Returns the path.
    """
    p = Path(path)
    folder = p.parent if str(p.parent) else Path('.')
    if not folder.is_dir():
        raise WeightsError(f'{folder}: no such folder for the weights file; create it first.')
    text = '# comm_planner weights file (format: docs/calibration.md)\n'
    text += yaml.safe_dump(wf.to_mapping(), sort_keys=False, default_flow_style=None, width=99)
    parse_weights(yaml.safe_load(text), str(p))     # what we write must load
    atomic_write_text(p, text)
    return p



def game_settings(cfg: Any, prior: str | None = None) -> dict[str, Any]:
    """The `game:` mapping of a weights file from a core.game.GameConfig (switches and priors)."""
    out: dict[str, Any] = {}
    if prior is not None:
        out['prior'] = prior
    if prior is None or cfg.prior_md.name != prior or cfg.prior_thwf.name != prior:
        out['prior_md'] = cfg.prior_md.name
        out['prior_thwf'] = cfg.prior_thwf.name
    for k in GAME_BOOL_KEYS:
        out[k] = bool(getattr(cfg, k))
    out['inquiry_mode'] = cfg.inquiry_mode
    out['sigma_next'] = float(cfg.sigma_next)
    for k in READING_KEYS:
        out[k] = str(getattr(cfg, k))
    return out


def apply_game_settings(base: Any, settings: Mapping[str, Any]) -> Any:
    """A core.game.GameConfig: `base` with a weights file's `game:` settings applied.

    'prior' sets both priors by name (default shape parameters of core/priors.py); 'prior_md' /
    'prior_thwf' override one belief. Imports the game (torch) only when called.
    """
    import dataclasses

    from comm_planner.core.priors import PriorConfig
    unknown = sorted(set(settings) - set(GAME_KEYS))
    if unknown:
        raise WeightsError(f'game settings: unknown key(s) {", ".join(unknown)}; known: '
                           f'{", ".join(GAME_KEYS)}.')
    kw: dict[str, Any] = {k: settings[k] for k in GAME_BOOL_KEYS + READING_KEYS
                          + ('inquiry_mode', 'sigma_next') if k in settings}
    both = settings.get('prior')
    for k in ('prior_md', 'prior_thwf'):
        name = settings.get(k, both)
        if name is not None:
            if name not in PRIOR_NAMES:
                raise WeightsError(f'game settings: {k} {name!r} is not one of '
                                   f'{", ".join(PRIOR_NAMES)}.')
            kw[k] = PriorConfig(name)
    return dataclasses.replace(base, **kw)


def to_core(wf: WeightsFile, base: Any = None) -> tuple[Any, Any, np.ndarray]:
    """(core.game.Weights, core.plan.CoreConfig, scales (9,)) of a loaded weights file.

    The file's lattice / features mappings override `base` (default: config/core.yaml) key by
    key; its game settings are applied with apply_game_settings. Imports the core (torch)
    only when called.
    """
    from comm_planner.config import from_mapping, to_mapping
    from comm_planner.core.features import FeatureConfig
    from comm_planner.core.game import Weights, scales_vector
    from comm_planner.core.lattice import LatticeConfig
    from comm_planner.core.plan import CoreConfig
    from comm_planner.io.model import load_core_config
    base = load_core_config() if base is None else base
    where = f'weights file ({wf.model})'
    lattice = from_mapping(LatticeConfig, {**to_mapping(base.lattice), **dict(wf.lattice)},
                           f'{where}: lattice')
    features = from_mapping(FeatureConfig, {**to_mapping(base.features), **dict(wf.features)},
                            f'{where}: features')
    game = apply_game_settings(base.game, file_game_settings(wf))
    weights = Weights.from_values(wf.theta_e, wf.theta_o, wf.theta_sc)
    core = CoreConfig(lattice, features, game, base.safety, base.planner)
    return weights, core, scales_vector(wf.scales)
