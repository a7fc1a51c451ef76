"""`comm-planner diagnose-channel`: the channel figures of every scene of some pair bags
(calib/channel_diagnosis.py)."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'diagnose-channel', help='channel figures (TV, I, p_LC) of every scene of pair bags',
        description='Play every N-th scene of the pair bags with one weights file (its lattice, '
                    'features and game reading) and measure the communicative channels '
                    '(core/channel.py): per scene the spread of each utility, the mutual '
                    'information I(e) between the object response and theta_THWF, the total '
                    'variations TV_thwf and TV_md, the next-move prediction p_LC and whether '
                    'the object has a real leader in range. Writes scenes.csv, pairs.md, '
                    'summary.json, golden.md (the cut-in scene) and response.png (the '
                    "object's response per theta_THWF bin, the paper's Fig. 195) into --out.")
    p.add_argument('bags', type=Path, metavar='BAGS',
                   help='a pair bag folder (bags/<pair_id>) or a folder of pair bags')
    p.add_argument('--weights', type=Path, default=None, metavar='FILE',
                   help='weights YAML (comm_planner.weights/1); default: the shipped weights '
                        '(config/default_weights.yaml), as the planner')
    p.add_argument('--config', type=Path, default=None, metavar='YAML',
                   help='core configuration the weights file overrides (default: '
                        'config/core.yaml of the package)')
    p.add_argument('--every', type=int, default=1, metavar='N',
                   help='take scenes 0, N, 2N, ... of each pair (default 1: all)')
    p.add_argument('--out', type=Path, required=True, metavar='DIR',
                   help='output folder (created; its files are replaced)')
    p.add_argument('--scene', default=None, metavar='PAIR:INDEX',
                   help='the scene of response.png (e.g. S001:10); default: the selected scene '
                        'with the largest I(e*)')
    p.add_argument('--no-gate', action='store_true',
                   help="e* = the game's most probable candidate; default: the candidate the "
                        'planner executes (after the safety gate, config/core.yaml safety)')
    p.set_defaults(func=cmd_diagnose_channel)


def cmd_diagnose_channel(args: argparse.Namespace) -> int:
    from comm_planner.calib.channel_diagnosis import diagnose_channel
    d = diagnose_channel(args.bags, args.out, weights_path=args.weights,
                         core_config=args.config, every=args.every, scene=args.scene,
                         gate=not args.no_gate)
    print(d.table)
    print(f'\nH(θ_THWF) = {d.h_thwf_nats:.4f} nats; figure scene {d.figure_scene}')
    for p in d.written:
        print(f'wrote {p}')
    return 0
