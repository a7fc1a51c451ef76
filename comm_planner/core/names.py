"""The core's name tuples, pure data (no numpy, no torch): the modules that must not load the
game (the CLI's --help, weights-file validation, node parameter tables) import them from here,
the core modules that own them re-export them.
"""
from __future__ import annotations

SC_NAMES = ('si', 'pride', 'inquiry', 'benef')          # theta_sc order (core.game, eq:sc)
PRIOR_NAMES = ('uniform', 'normal', 'bimodal', 'beta', 'custom')   # core.priors.PriorConfig
# the priors given by name (a 'custom' prior is given by its probabilities)
NAMED_PRIORS = tuple(p for p in PRIOR_NAMES if p != 'custom')
OBJECT_MODELS = ('log', 'idm', 'level1', 'sumo')   # core.sim; 'sumo': the world drives it
BELIEF_MODES = ('per_scene', 'recursive')          # core.sim / the belief updater
LEVEL1_CHOICES = ('sample', 'mode')                # core.sim: the level-1 object's response
CHOICE_RULES = ('candidate', 'manoeuvre', 'hazard')  # core.plan: which candidate is executed
# core.sim's ego: the planner, or a rule-based driver (core.ego_drivers; 'sumo': SUMO's own)
EGO_DRIVERS = ('planner', 'idm_mobil', 'constant_velocity', 'log_replay', 'sumo')
FOLLOWER_MODELS = ('idm', 'acc')                   # core.safety: the new follower's response
