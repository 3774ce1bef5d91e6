"""The names of the simulator's built-in scenarios (aligner.sim.trajectory builds them), in a
module the command line's parser imports without the simulator's scipy.integrate."""
from __future__ import annotations

SCENARIOS = ("S1", "S2", "S3", "S4")
