"""The windowed least-squares estimator (method "windowed"), moved into a package.

Transitional: the whole module is aligner.estimators.windowed.method for this one commit
(a pure move, so that its history follows); the next commit splits it by job.
"""
from .method import *  # noqa: F401,F403
from .method import _compiled, _compiled_loops, _compiled_step, _mapped, _mapped_normal  # noqa: F401
