"""`comm-planner plan-scene`: plan one scene of a pair bag and print the decision.

Prints the chosen trajectory, the top candidates with their probabilities, the four utilities,
the functional rewards, both beliefs and the P-I / P-P plane values (core.plan.plan_scene).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from comm_planner.errors import ConfigError

if TYPE_CHECKING:
    from comm_planner.core.plan import ScenePlan
    from comm_planner.core.scene import Scene

def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'plan-scene', help='plan one scene of a pair bag with the level-2 communicative game',
        description='Compute the candidate lattices, features and the level-2 game for scene N '
                    'of a pair bag and print the chosen trajectory, the top candidates with '
                    'their probabilities, the four utilities, the beliefs and the P-I / P-P '
                    'plane values. Without --weights: the documented default weights '
                    '(core.game.default_weights) with feature scales computed over all scenes '
                    'of the pair. The prejudice uses the logged object motion (the object '
                    'candidate nearest to it at t0 + 3 s).')
    p.add_argument('bag', type=Path, metavar='BAG', help='a pair bag folder (bags/<pair_id>)')
    p.add_argument('--scene', type=int, required=True, metavar='N', help='scene index (0-based)')
    p.add_argument('--weights', type=Path, default=None, metavar='FILE',
                   help='weights YAML (comm_planner.weights/1); default: built-in defaults')
    p.add_argument('--top', type=int, default=5, metavar='K',
                   help='number of top candidates to print (default 5)')
    p.add_argument('--config', type=Path, default=None, metavar='YAML',
                   help='core configuration (default: config/core.yaml of the package)')
    p.add_argument('--json', action='store_true', help='print the whole plan as JSON instead')
    p.add_argument('--no-gate', action='store_true',
                   help="execute the game's most probable candidate (the safety gate, "
                        'config/core.yaml safety, is on by default)')
    p.set_defaults(func=run_plan_scene)


def _fmt(xs: np.ndarray, f: str = '{:7.3f}') -> str:
    return ' '.join(f.format(float(x)) for x in xs)


def run_plan_scene(args: argparse.Namespace) -> int:
    from comm_planner.io.scenes import plan_bag_scene

    if args.top < 1:
        raise ConfigError(f'--top must be >= 1, got {args.top}.')
    r = plan_bag_scene(args.bag, args.scene, weights_path=args.weights,
                       core_config=args.config, top_k=args.top, gate=not args.no_gate)
    if args.json:
        json.dump(r.plan.as_dict(), sys.stdout, indent=1)
        print()
        return 0
    _print_plan(r.plan, r.scene, r.source, r.n_obj)
    return 0


def _print_plan(plan: ScenePlan, scene: Scene, source: str, n_obj: int) -> None:
    out = print
    n_e = plan.probs.size
    out(f'pair {plan.pair_id} scene {plan.scene_index} ({scene.kind}), t0 = {scene.t0_s:.1f} s: '
        f'{n_e} ego x {n_obj} object candidates')
    out(f'weights: {source}')
    c = plan.chosen
    out(f'\nchosen trajectory: candidate {c}, lateral fraction {plan.lateral_target[c]:.2f} '
        f'(0 keep .. 1 change), terminal speed {plan.terminal_speed_mps[c]:.2f} m/s, '
        f'P = {plan.probs[c]:.4f}')
    g = plan.gate
    if g is None:
        out("safety gate: off (the game's most probable candidate)")
    else:
        rules = ', '.join(f'{k} {v}' for k, v in g.pruned_by_rule.items() if v) or 'none'
        what = ('the most probable safe candidate' if not g.fallback_used else
                f'fallback {g.fallback}' + (' (the emergency stop, reported with this '
                                            "candidate's game values)" if g.trajectory
                                            is not None else ''))
        out(f'safety gate: {g.n_pruned} of {n_e} candidates pruned (failing: {rules}); '
            f"executed: {what}; the game's own choice: {plan.game_chosen}")
    step = max(1, int(round(0.5 / float(plan.t_s[1] - plan.t_s[0])))) if plan.t_s.size > 1 else 1
    sel = slice(None, None, step)
    out('  t [s]    ' + _fmt(plan.t_s[sel], '{:7.1f}'))
    out('  x [m]    ' + _fmt(plan.path_x_m[sel], '{:7.1f}'))
    out('  y [m]    ' + _fmt(plan.path_y_m[sel], '{:7.2f}'))
    out('  vx [m/s] ' + _fmt(plan.path_vx_mps[sel], '{:7.2f}'))
    out(f'\ntop {plan.top_indices.size} candidates of P(zeta_E | x0) '
        f'(entropy {plan.entropy_nats:.3f} nats):')
    out('  rank  cand  lateral  v_T[m/s]  P          r_si      r_pride   r_inquiry  r_benef')
    for r, (i, p) in enumerate(zip(plan.top_indices, plan.top_probs), start=1):
        u = plan.utilities[i]
        out(f'  {r:4d}  {i:4d}  {plan.lateral_target[i]:7.2f}  {plan.terminal_speed_mps[i]:8.2f}'
            f'  {p:.3e}  {u[0]:8.4f}  {u[1]:8.4f}  {u[2]:9.5f}  {u[3]:8.4f}')
    if plan.human_ego is not None:
        rank = int(np.sum(plan.probs > plan.probs[plan.human_ego])) + 1
        out(f'  human ego matched to candidate {plan.human_ego} (rank {rank}, '
            f'P = {plan.probs[plan.human_ego]:.3e})')
    u = plan.chosen_utilities
    out(f'\nutilities of the chosen action (theta_sc = {_fmt(plan.theta_sc, "{:.3f}").strip()}):')
    out(f'  r_si {u["si"]:.4f}   r_pride {u["pride"]:.4f}   r_inquiry {u["inquiry"]:.5f} nats'
        f'   r_benef {u["benef"]:.4f}')
    out('functional rewards theta_E[k] E[f_k] of the chosen action:')
    out('  ' + '  '.join(f'{n} {v:.4f}' for n, v in zip(plan.feature_names, plan.functional)))
    for b in (plan.theta_md, plan.theta_thwf):
        out(f'\nbelief {b.name} (bins {_fmt(b.bin_centers, "{:.2f}").strip()}):')
        out(f'  prior      {_fmt(b.prior, "{:.4f}")}')
        out(f'  posterior  {_fmt(b.posterior, "{:.4f}")}   KL {b.kl_nats:.5f} nats, '
            f'H {b.entropy_nats:.4f} nats')
    obs = (f'observed object motion: candidate {plan.observed_obj}'
           if plan.observed_obj is not None else 'expected over the object responses')
    out(f'  theta_thwf posterior after the {obs}')
    pl = plan.planes
    out('\nP-I / P-P planes:')
    out(f'  pride     {pl.pride:.5f}   bounds over ego candidates [{pl.pride_min:.5f}, '
        f'{pl.pride_max:.5f}]')
    out(f'  inquiry   {pl.inquiry:.5f}   bounds over ego candidates [{pl.inquiry_min:.5f}, '
        f'{pl.inquiry_max:.5f}]')
    out(f'  prejudice {pl.prejudice:.5f}   bounds over object candidates [{pl.prejudice_min:.5f}'
        f', {pl.prejudice_max:.5f}] ({plan.prejudice_source})')
    out(f'  P-I tendency {pl.pi_tendency:+.4f} (+ expression / - elicitation), intensity '
        f'{pl.pi_intensity:.4f}')
    out(f'  P-P tendency {pl.pp_tendency:+.4f} (+ directive / - compliance), intensity '
        f'{pl.pp_intensity:.4f}')
    out(f'\ntime: features {plan.features_s * 1e3:.1f} ms, game {plan.game_s * 1e3:.1f} ms')
