"""`python -m comm_planner.cli`: the `comm-planner` command without an installed entry point."""
import sys

from comm_planner.cli import main

sys.exit(main())
