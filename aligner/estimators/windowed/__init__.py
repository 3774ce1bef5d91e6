"""The windowed least-squares estimator (method "windowed", CasADi), a package by job.

The design (docs/formulation.md section 4.2) in full is docs/methods/windowed.md: the
slave INS's errors eps, dv against the master, their step increments whitened by the
sensor noise integrated over each step (the exact likelihood, so (J^T W J)^-1 is the
Cramer-Rao bound), the unknowns b_a, b_g and optionally mu, lever arm, time offset and
the axis matrices (docs/sensor-model.md), the flexure nuisance in the covariance,
Gauss-Newton over a batch, growing or sliding window, the causal bootstrap for large
biases, and the compiled step.

The modules: model (the unknowns, the node columns, the CasADi step, WindowedData),
data (prepare: the slave INS errors as the model's nodes), noise (whitening, the
densities from the record, the consistency check), fit (the batch fit every window
starts from, fit and noise iterated together), solve (the compiled steps, normal
equations, Gauss-Newton, the result vectors), windows (growing and sliding windows),
flexure (the flexure nuisance), method (estimate_windowed, estimate_segment, the
bootstrap); the JIT is aligner.runtime.casadi_jit.

This package's public face, re-exported here for users of the package (the code in
aligner, the tests and the benchmarks import the modules that define them):
:func:`estimate_windowed`, :func:`estimate_segment`, :func:`prepare`
(:class:`WindowedData`), :func:`gauss_newton`, :class:`GrowingWindow`,
:class:`SlidingWindow`; the noise of a grade comes from aligner.core.grades.noise_densities.
"""
from .data import prepare
from .method import estimate_segment, estimate_windowed
from .model import WindowedData
from .solve import gauss_newton
from .windows import GrowingWindow, SlidingWindow

__all__ = ["GrowingWindow", "SlidingWindow", "WindowedData", "estimate_segment", "estimate_windowed",
           "gauss_newton", "prepare"]
