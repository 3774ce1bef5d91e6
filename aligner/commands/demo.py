"""`aligner demo`: the paper's experiment end to end (placeholder until issue 4 lands)."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("demo", help="simulate the paper's experiment and estimate the biases")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import misalignment
    import numpy as np

    eps = misalignment.misalignment(np.zeros(3), np.array([1e-3, -2e-3, 3e-3]), order="exact")
    print("misalignment of a (1e-3, -2e-3, 3e-3) rad Euler offset at level attitude, rad:", eps)
    return 0
