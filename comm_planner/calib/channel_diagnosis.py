"""Channel diagnostics of pair bags (`comm-planner diagnose-channel`, docs/core.md).

For one weights file (its lattice, features and game settings: its reading, io.weights.to_core)
every selected scene is played (core.game.play) and measured with core.channel.scene_channel
(docs/core.md, "Channel diagnostics"). Writes into --out:

  scenes.csv     one row per scene: pair_id, index, kind, leader_in_range, thw_lead_t0_s and
                 every ChannelMetrics field
  pairs.md       per pair (and all scenes): medians of the figures, share with a leader in range
  summary.json   the same aggregates, the weights, reading and the figure's scene
  golden.md      core.channel.golden_figures of the cut-in scene at GOLDEN_GAPS_M
  response.png   P(zeta_O | e*, theta_THWF = q) over the object's terminal speed, per bin q
                 (the paper's Fig. 195): the chosen scene, and the cut-in scene's lane change

"Leader in range": the target-lane leader (FV2) exists with its front bumper ahead of the
object's at t0 and the object's time headway to it, gap / max(v_O, speed_floor) with
gap = max(x_FV2 - L_FV2 - x_O, 0), is below the features' thw_cap_s (the game's test of a real
leader, core.game.to_tensors, for the object's own leader).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from comm_planner.errors import BagError, ConfigError

if TYPE_CHECKING:
    from comm_planner.core.channel import ChannelMetrics
    from comm_planner.core.features import FeatureConfig, SceneFeatures
    from comm_planner.core.game import GameResult
    from comm_planner.core.scene import Scene

log = logging.getLogger('comm_planner.diagnose_channel')

GOLDEN_GAPS_M = (8.0, 10.0, 12.0)   # [m] the cut-in gaps of golden.md (as compare-readings)
FIGURE_GAP_M = 10.0                 # [m] the cut-in gap of response.png's second panel

# pairs.md / summary.json: (key, column header, ChannelMetrics field whose median it is)
AGGREGATES = (
    ('spread_si', 'ΔR_SI', 'spread_si'),
    ('spread_pride', 'ΔR_pride', 'spread_pride'),
    ('spread_inquiry', 'ΔR_inq', 'spread_inquiry'),
    ('spread_benef', 'ΔR_benef', 'spread_benef'),
    ('mi_chosen_nats', 'I(e*)', 'mi_chosen_nats'),
    ('mi_best_nats', 'max I', 'mi_best_nats'),
    ('tv_thwf_chosen', 'TV_thwf(e*)', 'tv_thwf_chosen'),
    ('tv_md_chosen', 'TV_md(e*)', 'tv_md_chosen'),
    ('vf_range_chosen', 'vf range', 'vf_range_chosen'),
    ('p_lc_interior', 'p_LC int.', 'p_lc_interior'),
    ('p_lc_min', 'min p_LC', 'p_lc_min'),
    ('p_lc_max', 'max p_LC', 'p_lc_max'),
    ('pbar_keep_max', 'max p̄ LK', 'pbar_keep_max'),
)


# ---- per scene ------------------------------------------------------------------------------

def leader_thw_t0(scene: Scene, fc: FeatureConfig) -> float:
    """The object's time headway to the target-lane leader at t0 [s]; inf without one (no
    leader, or its front bumper not ahead of the object's), as core.features measures it."""
    if scene.lead_target is None:
        return math.inf
    x_l, _, _, len_l = (float(v) for v in np.asarray(scene.lead_target, dtype=float)[0])
    o = scene.obj
    if not x_l > o.x_m:
        return math.inf
    return max(x_l - len_l - o.x_m, 0.0) / max(o.vx_mps, fc.speed_floor_mps)


@dataclass(frozen=True)
class SceneRow:
    pair_id: str
    index: int
    kind: str
    leader_in_range: bool
    thw_lead_t0_s: float
    metrics: ChannelMetrics

    def as_dict(self) -> dict[str, Any]:
        return {'pair_id': self.pair_id, 'index': self.index, 'kind': self.kind,
                'leader_in_range': self.leader_in_range, 'thw_lead_t0_s': self.thw_lead_t0_s,
                **self.metrics.as_dict()}


@dataclass(frozen=True)
class Played:
    """One played scene: its row, the game result and the scene's features."""

    row: SceneRow
    result: GameResult
    features: SceneFeatures


def play_scene(scene: Scene, weights: Any, core_cfg: Any, scales: np.ndarray) -> Played:
    """Features, game (inference mode) and channel figures of one scene."""
    import torch

    from comm_planner.core.channel import scene_channel
    from comm_planner.core.game import play
    from comm_planner.core.plan import prepare_scene
    from comm_planner.core.safety import gate
    prep = prepare_scene(scene, core_cfg, scales)
    with torch.inference_mode():
        result = play(prep.tensors, weights, core_cfg.game)
        chosen = None
        if core_cfg.safety.enabled:   # e* = the most probable safe candidate (scene by scene)
            chosen = gate(scene, prep.features.ego, prep.features.obj,
                          torch.exp(result.log_p_ego).numpy(),
                          torch.exp(result.log_p_obj_given_ego).numpy(), core_cfg.safety).chosen
        m = scene_channel(result, prep.features.ego.lateral_target, chosen)
    thw = leader_thw_t0(scene, core_cfg.features)
    row = SceneRow(scene.pair_id, scene.index, scene.kind,
                   bool(thw < core_cfg.features.thw_cap_s), thw, m)
    return Played(row, result, prep.features)


# ---- aggregates -----------------------------------------------------------------------------

def _median(xs: list[float]) -> float:
    a = np.asarray(xs, dtype=float)
    a = a[~np.isnan(a)]
    return float(np.median(a)) if a.size else math.nan


def aggregate(rows: list[SceneRow]) -> dict[str, Any]:
    """n_scenes, leader_in_range_share and median_<key> of AGGREGATES over `rows`."""
    out: dict[str, Any] = {'n_scenes': len(rows),
                           'leader_in_range_share': float(np.mean([r.leader_in_range
                                                                   for r in rows]))}
    for key, _, field in AGGREGATES:
        out[f'median_{key}'] = _median([getattr(r.metrics, field) for r in rows])
    return out


def pairs_table(aggs: dict[str, dict[str, Any]]) -> str:
    """The Markdown table of pairs.md (one row per key of `aggs`, in order)."""
    head = ['pair', 'n', 'leader'] + [h for _, h, _ in AGGREGATES]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for name, a in aggs.items():
        cells = [name, str(a['n_scenes']), f'{a["leader_in_range_share"]:.2f}']
        cells += [f'{a[f"median_{k}"]:.3g}' for k, _, _ in AGGREGATES]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


# ---- output files ---------------------------------------------------------------------------

def _csv_text(rows: list[SceneRow]) -> str:
    buf = io.StringIO()
    names = list(rows[0].as_dict())
    w = csv.DictWriter(buf, fieldnames=names, lineterminator='\n')
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.as_dict().items()})
    return buf.getvalue()


def _golden_md(golden: list[dict[str, Any]], source: str) -> str:
    names = list(golden[0])
    lines = ['# Golden cut-in scene (core.channel.cut_in_scene)', '',
             f'Weights: {source}. toward = the lane-change candidate at the current speed, back '
             '= lane keeping at the lowest terminal speed; I [nats], speeds [m/s].', '',
             '| ' + ' | '.join(names) + ' |', '|' + '---|' * len(names)]
    for g in golden:
        lines.append('| ' + ' | '.join(f'{g[n]:.4g}' for n in names) + ' |')
    return '\n'.join(lines) + '\n'


def _by_speed(resp: np.ndarray, v_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S,) distinct terminal speeds and (Q, S) the response summed over the candidates of
    each speed (the object's lateral offsets marginalised out)."""
    speeds, inv = np.unique(np.round(v_obj, 9), return_inverse=True)
    out = np.zeros((resp.shape[0], speeds.size))
    np.add.at(out.T, inv, resp.T)
    return speeds, out


def response_figure(panels: list[dict[str, Any]], centers: np.ndarray) -> Any:
    """One panel per dict (keys resp (Q, O), v_obj (O,), title): P(zeta_O | e, theta_THWF = q)
    marginalised over the lateral offsets, against the terminal speed, one line per bin."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels), 4.5),
                             layout='constrained', squeeze=False)
    for ax, pn in zip(axes[0], panels, strict=True):
        speeds, p = _by_speed(pn['resp'], pn['v_obj'])
        for q, c in enumerate(centers):
            ax.plot(speeds, p[q], 'o-', ms=3, label=f'θ_THWF = {c:.2f}')
        ax.set_xlabel("object candidate's terminal speed [m/s]")
        ax.set_ylabel('P(ζ_O | ζ_E, θ_THWF)')
        ax.set_title(pn['title'], fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def _golden_panel(weights: Any, core_cfg: Any, scales: np.ndarray) -> dict[str, Any]:
    """The cut-in scene's lane-change candidate (lateral 1 at the current speed), as
    core.channel.golden_figures picks it."""
    from comm_planner.core.channel import cut_in_scene, candidate_information, response_by_thwf
    scene = cut_in_scene(FIGURE_GAP_M)
    pl = play_scene(scene, weights, core_cfg, scales)
    lat = np.asarray(pl.features.ego.lateral_target, dtype=float)
    v_e = np.asarray(pl.features.ego.terminal_speed_mps, dtype=float)
    toward = int(np.flatnonzero((lat == 1.0) & np.isclose(v_e, scene.ego.vx_mps))[0])
    mi = float(candidate_information(pl.result)[toward])
    h = pl.row.metrics.h_thwf_nats
    return {'resp': response_by_thwf(pl.result, toward), 'v_obj': _obj_speeds(pl),
            'title': f'golden cut-in (gap {FIGURE_GAP_M:g} m), lane change at v0 (candidate '
                     f'{toward})\nI = {mi:.3f} nats, H(θ_THWF) = {h:.3f} nats'}


def _obj_speeds(pl: Played) -> np.ndarray:
    return np.asarray(pl.features.obj.terminal_speed_mps, dtype=float)


def _scene_panel(pl: Played) -> dict[str, Any]:
    from comm_planner.core.channel import response_by_thwf
    m = pl.row.metrics
    e = m.chosen
    lat = float(pl.features.ego.lateral_target[e])
    v_t = float(pl.features.ego.terminal_speed_mps[e])
    return {'resp': response_by_thwf(pl.result, e), 'v_obj': _obj_speeds(pl),
            'title': f'{pl.row.pair_id}:{pl.row.index}, chosen candidate e* = {e} (lateral '
                     f'{lat:.2f}, v_T {v_t:.1f} m/s)\nI(e*) = {m.mi_chosen_nats:.3f} nats, '
                     f'H(θ_THWF) = {m.h_thwf_nats:.3f} nats'}


# ---- the diagnosis ----------------------------------------------------------------------------

def parse_scene(text: str | None) -> tuple[str, int] | None:
    """PAIR:INDEX -> (pair, index); ConfigError naming the bad value."""
    if text is None:
        return None
    pair, sep, idx = text.rpartition(':')
    try:
        index = int(idx)
    except ValueError:
        index = -1
    if not sep or not pair or index < 0:
        raise ConfigError(f'--scene {text!r}: expected PAIR:INDEX with a scene index >= 0 '
                          '(e.g. S001:10).')
    return pair, index


@dataclass(frozen=True)
class Diagnosis:
    """What `diagnose_channel` wrote: the pairs table, H(theta_THWF), the figure's scene."""

    table: str
    h_thwf_nats: float
    figure_scene: str
    written: list[Path]


def diagnose_channel(bags_path: Path, out: Path, weights_path: Path | None = None,
                     core_config: Path | None = None, every: int = 1,
                     scene: str | None = None, gate: bool = True) -> Diagnosis:
    """Play every `every`-th scene of the pair bags under `bags_path` with one weights file
    (default: the shipped weights) and write scenes.csv, pairs.md, summary.json, golden.md and
    response.png into `out` (module docstring). `scene` (PAIR:INDEX) picks the figure's scene."""
    import torch

    from comm_planner.core.channel import golden_figures
    from comm_planner.io.bagio import find_pair_bags, load_record
    from comm_planner.io.scenes import load_pair
    from comm_planner.io.files import atomic_write_text, json_ready
    from comm_planner.io.model import load_core_config, load_model
    from comm_planner.io.weights import file_game_settings
    from comm_planner.resources import shown_path

    if every < 1:
        raise ConfigError(f'--every must be >= 1, got {every}.')
    want = parse_scene(scene)
    torch.set_num_threads(1)   # small tensors: threads only add overhead (bench/bench_game.py)
    bags = find_pair_bags(bags_path)
    model = load_model(weights_path, load_core_config(core_config))
    wpath, wf = model.path, model.file
    weights, core_cfg, scales = model.weights, model.core, model.scales
    if not gate:
        core_cfg = dataclasses.replace(
            core_cfg, safety=dataclasses.replace(core_cfg.safety, enabled=False))
    source = f'{shown_path(wpath)} (model {wf.model})'
    if want is not None:   # check the figure's scene before any work
        bag = next((b for b in bags if b.name == want[0]), None)
        if bag is None:
            raise ConfigError(f'--scene {scene}: no pair {want[0]!r} in {bags_path} '
                              f'(pairs: {", ".join(b.name for b in bags)}).')
        n = load_record(bag).n_scenes
        if want[1] >= n:
            raise ConfigError(f'--scene {scene}: pair {want[0]} has {n} scene(s), '
                              f'indices 0 .. {n - 1}.')

    played: list[Played] = []
    figure: Played | None = None
    for bag in bags:
        pair = load_pair(bag)
        sel = list(range(0, pair.n_scenes, every))
        log.info('%s: %d of %d scenes', pair.pair_id, len(sel), pair.n_scenes)
        for i in sel:
            played.append(play_scene(pair.scene(i), weights, core_cfg, scales))
        if want is not None and want[0] == bag.name:
            figure = next((p for p in played[-len(sel):] if p.row.index == want[1]), None) \
                or play_scene(pair.scene(want[1]), weights, core_cfg, scales)
    if not played:
        raise BagError(f'{bags_path}: no scenes to diagnose.')
    if figure is None:
        figure = max(played, key=lambda p: p.row.metrics.mi_chosen_nats)
    rows = [p.row for p in played]

    aggs: dict[str, dict[str, Any]] = {}
    for pid in dict.fromkeys(r.pair_id for r in rows):
        aggs[pid] = aggregate([r for r in rows if r.pair_id == pid])
    aggs['all'] = aggregate(rows)
    golden = [golden_figures(weights, core_cfg, scales, g).as_dict() for g in GOLDEN_GAPS_M]

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = pairs_table(aggs)
    h = rows[0].metrics.h_thwf_nats
    written = [
        atomic_write_text(out / 'scenes.csv', _csv_text(rows)),
        atomic_write_text(out / 'pairs.md', (
            f'# Channel figures per pair (comm-planner diagnose-channel)\n\n'
            f'Weights: {source}; every {every}. scene. Medians over the scenes; leader = '
            f'share of scenes with a real leader of the object in range at t0; I in nats (at '
            f'most H(θ_THWF) = {h:.4f} nats); ΔR = max - min over the ego candidates.\n\n'
            f'{table}\n')),
        atomic_write_text(out / 'summary.json', json.dumps(json_ready({
            'format': 'comm_planner.channel_diagnosis/1', 'weights': shown_path(wpath),
            'model': wf.model, 'game': file_game_settings(wf), 'every': every,
            'h_thwf_nats': h, 'pairs': {k: v for k, v in aggs.items() if k != 'all'},
            'all': aggs['all'], 'golden': golden,
            'figure_scene': {'pair_id': figure.row.pair_id, 'index': figure.row.index,
                             'chosen': figure.row.metrics.chosen,
                             'mi_chosen_nats': figure.row.metrics.mi_chosen_nats},
        }), indent=1, allow_nan=False) + '\n'),
        atomic_write_text(out / 'golden.md', _golden_md(golden, source)),
    ]
    fig = response_figure([_scene_panel(figure),
                           _golden_panel(weights, core_cfg, scales)],
                          np.asarray(core_cfg.game.thwf_centers, dtype=float))
    png = out / 'response.png'
    from comm_planner.io.files import save_figure
    save_figure(fig, png, dpi=120)
    import matplotlib.pyplot as plt
    plt.close(fig)
    written.append(png)
    return Diagnosis(table, h, f'{figure.row.pair_id}:{figure.row.index}', written)
