"""Closed-loop simulation at the edges: pair bags -> core.sim episodes, the `simulate` command,
its reports, and the comparison of weights files (the pure loop is core/sim.py)."""
from comm_planner.core.names import CHOICE_RULES, EGO_DRIVERS, FOLLOWER_MODELS

# what moves every vehicle but the ego (core.sim's pure world, or closed_loop.sumo_world); the
# SUMO world's traffic and leader modes (SumoSettings checks them). Pure data: the CLI's --help
# reads them without loading the simulation.
WORLDS = ('pure', 'sumo')
TRAFFIC_MODES = ('sumo', 'log')
LEADER_MODES = ('nearest', 'log')
# episodes per batch of `comm-planner simulate --batch` (core/batch_sim.py; docs/performance.md)
DEFAULT_BATCH = 8
# `simulate --planner LABEL:KEY=VALUE`: each key with the values it takes and what it sets
# (closed_loop.inputs.parse_planner_settings reads them; --help and docs/closed_loop.md show
# this table).
PLANNER_SETTINGS = {
    'gate': ('on|off', 'the safety gate (safety.enabled)'),
    'choice': ('|'.join(CHOICE_RULES), 'the choice rule (planner.choice)'),
    'follower': ('|'.join(FOLLOWER_MODELS),
                 "the gate's model of the new follower (safety.follower_model)"),
    'theta_pride': ('V', "theta_pride replacing the weights file's"),
    'theta_inquiry': ('V', "theta_inquiry replacing the weights file's"),
    'ego': ('|'.join(EGO_DRIVERS), 'who drives the ego: the planner or a rule-based driver '
            '(core.ego_drivers; SimConfig.ego)'),
    'change_min': ('F in [0, 1)', 'the lateral fraction above which a candidate is a lane '
                   'change (planner.change_min_fraction)'),
}
