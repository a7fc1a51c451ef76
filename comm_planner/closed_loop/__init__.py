"""Closed-loop simulation at the edges: pair bags -> core.sim episodes, the `simulate` command,
its reports, and the comparison of weights files (the pure loop is core/sim.py)."""
