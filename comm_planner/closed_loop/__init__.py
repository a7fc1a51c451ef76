"""Closed-loop simulation at the edges: pair bags -> core.sim episodes, the `simulate` command,
its reports, and the comparison of weights files (the pure loop is core/sim.py)."""

# what moves every vehicle but the ego (core.sim's pure world, or closed_loop.sumo_world); the
# SUMO world's traffic and leader modes (SumoSettings checks them). Pure data: the CLI's --help
# reads them without loading the simulation.
WORLDS = ('pure', 'sumo')
TRAFFIC_MODES = ('sumo', 'log')
LEADER_MODES = ('nearest', 'log')
# episodes per batch of `comm-planner simulate --batch` (core/batch_sim.py; docs/performance.md)
DEFAULT_BATCH = 8
