"""How far the C and the Python Kalman filter are from a higher-precision evaluation of the same filter.

    python3 -m benchmarks.c_kalman_reference

The reference: the Python filter (ins="streaming", the C runtime's INS) with its
discretisation (aligner.estimators.kalman.model.series_discretise: Phi, Qd), the covariance
propagation and the Joseph update (the gain by a Cholesky solve) in numpy's long double;
the INS, the measurements and their Jacobians stay double, as both filters have them
bit for bit. On x86-64 long double is the 80-bit format (64-bit mantissa, 2^11 times a
double's); the script says so and stops where it is not wider than a double.

Records: tests/test_c_kalman.py's 21-state consumer case (S4 consumer grade, the filter
with mu and the lever arm, 20 s, two passes), its cross+mu case (S4 consumer grade with
axis matrices and the flexure simulated, the filter with the axis misalignment and mu,
10 s, two passes), and the record of benchmarks/c_speed_kalman.py's rounding-floor line where M is not
determined (S1 paper grade, level flight, 5 s, every option, one pass, seeds 1 to 4 and
four headings). Per record: the worst difference of the estimates (S4: every quantity
tests/test_c_kalman.py compares there; S1: the accelerometer biases) relative to each
series' largest value, for the Python filter, the C backend and the Python filter with
the slave's specific force scaled by 1 + 2^-52 and 1 - 2^-52, each against the
reference, and C against Python.
"""
from __future__ import annotations

import contextlib
import sys

import numpy as np

import aligner.estimators.kalman.model as kmodel
import aligner.estimators.kalman.steps as ksteps
from aligner.core.data import ImuData
from aligner.estimators.kalman.method import kalman_align
from aligner.sim.simulator import simulate

LD = np.longdouble

AXIS_OPTIONS = dict(estimate_misalignment=True, estimate_lever_arm=True, estimate_scale_factor=True,
                    estimate_axis_misalignment=True, flexure="gauss-markov")


def _cholesky(s):
    m = s.shape[0]
    low = np.zeros_like(s)
    for i in range(m):
        for j in range(i + 1):
            v = s[i, j] - sum(low[i, k] * low[j, k] for k in range(j))
            low[i, j] = np.sqrt(v) if i == j else v / low[j, j]
    return low


def _forward(low, b):
    y = np.array(b, dtype=LD)
    for i in range(low.shape[0]):
        y[i] = (y[i] - sum(low[i, k] * y[k] for k in range(i))) / low[i, i]
    return y


def _backward(low, y):
    x = np.array(y, dtype=LD)
    m = low.shape[0]
    for i in reversed(range(m)):
        x[i] = (x[i] - sum(low[k, i] * x[k] for k in range(i + 1, m))) / low[i, i]
    return x


def joseph_update_ld(x, p, h, r_diag, innov):
    """kalman.model.joseph_update in long double (the same products, S solved by Cholesky)."""
    x, p, h, r, innov = (np.asarray(a, LD) for a in (x, p, h, r_diag, innov))
    s = h @ p @ h.T + np.diag(r)
    s = 0.5 * (s + s.T)
    low = _cholesky(s)
    k = _backward(low, _forward(low, (p @ h.T).T)).T
    x = x + k @ innov
    ikh = np.eye(len(x), dtype=LD) - k @ h
    p = ikh @ p @ ikh.T + (k * r) @ k.T
    p = 0.5 * (p + p.T)
    white = _forward(low, innov)
    return x, p, float(white @ white), white.astype(float)


def series_discretise_ld(f, g, q_psd, dt_s):
    """kalman.model.series_discretise in long double."""
    f, g, q, dt = (np.asarray(a, LD) for a in (f, g, q_psd, dt_s))
    qc = np.einsum("kij,j,klj->kil", g, q, g)
    fdt = f * dt[:, None, None]
    phi = np.eye(f.shape[-1], dtype=LD) + fdt + fdt @ fdt / 2
    fq = f @ qc
    qd = qc * dt[:, None, None] + (fq + np.swapaxes(fq, 1, 2)) * (dt**2 / 2)[:, None, None]
    return phi, qd


def _none():
    return None


@contextlib.contextmanager
def long_double_filter():
    """The Python filter's covariance, gain and discretisation in long double while inside;
    numpy.linalg (which has no long double) handed doubles of what the filter's summary
    steps decompose after the run."""
    saved = ksteps.joseph_update, kmodel.series_discretise, ksteps.library
    names = ("inv", "eigh", "eigvalsh", "pinv", "svd", "solve", "cholesky")
    linalg = {name: getattr(np.linalg, name) for name in names}

    def as_double(fn):
        return lambda a, *args, **kw: fn(np.asarray(a, float) if np.asarray(a).dtype == LD else a, *args, **kw)

    # the numpy step loop (aligner.estimators.kalman.steps: the compiled one is double only)
    ksteps.joseph_update, kmodel.series_discretise, ksteps.library = joseph_update_ld, series_discretise_ld, _none
    for name, fn in linalg.items():
        setattr(np.linalg, name, as_double(fn))
    try:
        yield
    finally:
        ksteps.joseph_update, kmodel.series_discretise, ksteps.library = saved
        for name, fn in linalg.items():
            setattr(np.linalg, name, fn)


def _worst(a, b, names) -> float:
    """The worst |a - b| over names and epochs after the prior, relative to each column's
    largest |a| (columns zero throughout, or NaN where an entry is not a state, skipped)."""
    out = 0.0
    for name in names:
        x, y = getattr(a, name), getattr(b, name)
        if x is None:
            continue
        x, y = np.asarray(x, float)[1:], np.asarray(y, float)[1:]
        scale = np.where(np.isnan(x), 0.0, np.abs(x)).max(axis=0)
        keep = scale > 0
        out = max(out, float(np.nanmax(np.abs(x - y)[:, keep] / scale[keep])))
    return out


S4_NAMES = ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps",
            "misalignment_rad", "sigma_misalignment_rad", "lever_arm_m", "sigma_lever_arm_m", "axis_matrix_acc",
            "axis_matrix_gyro", "sigma_axis_matrix_acc", "sigma_axis_matrix_gyro")


def compare(master, slave, kw, names):
    """(Python, C, Python with f x (1 + 2^-52), with f x (1 - 2^-52)) against the reference,
    and C against Python: the worst difference over names (_worst)."""
    def run(sl, extra):
        return kalman_align(master, sl, {**kw, **extra}).details

    with long_double_filter():
        ref = run(slave, {"ins": "streaming"})
    py = run(slave, {"ins": "streaming"})
    c = run(slave, {"backend": "c"})
    pert = [run(ImuData(slave.t_s, slave.f_b_mps2 * (1.0 + e), slave.w_ib_b_radps, slave.samples),
                {"ins": "streaming"}) for e in (2.0**-52, -(2.0**-52))]
    return {"Python": _worst(ref, py, names), "C": _worst(ref, c, names),
            "Python f(1+2^-52)": _worst(ref, pert[0], names), "Python f(1-2^-52)": _worst(ref, pert[1], names),
            "C - Python": _worst(py, c, names),
            "Python' - Python": max(_worst(py, q, names) for q in pert)}


def main() -> None:
    info = np.finfo(LD)
    print("command: python3 -m benchmarks.c_kalman_reference")
    print(f"long double: {info.nmant + 1}-bit mantissa (double 53), eps {float(info.eps):.1e}")
    if info.nmant <= np.finfo(float).nmant:
        print("long double is no wider than double here: no reference")
        sys.exit(0)
    cols = ("Python", "C", "Python f(1+2^-52)", "Python f(1-2^-52)", "C - Python", "Python' - Python")
    print()
    print("worst difference relative to each series' largest value; the first four against the long-double reference")
    print()
    print("| record | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=20.0, seed=5, lever_arm_m=[1.0, -0.5, 0.3],
                   misalignment_rad=[1e-3, -2e-3, 1.5e-3])
    r = compare(sim.master, sim.slave, {"grade": "consumer", "estimate_misalignment": True,
                                        "estimate_lever_arm": True}, S4_NAMES)
    print("| S4 consumer, 21 states (tests/test_c_kalman.py), 20 s | " + " | ".join(f"{r[k]:.1e}" for k in cols) + " |")
    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=10.0, seed=5, lever_arm_m=[1.0, -0.5, 0.3],
                   misalignment_rad=[1e-3, -2e-3, 1.5e-3], axis_matrix_acc=[2e-3, -1e-3, 1.5e-3, 5e-4, -4e-4, 3e-4],
                   axis_matrix_gyro=[1e-3, -2e-3, 5e-4, 6e-4, -3e-4, 2e-4], flexure_sigma_rad=1e-3,
                   flexure_freq_hz=2.0, flexure_damping=0.1)
    r = compare(sim.master, sim.slave, {"grade": "consumer", "estimate_axis_misalignment": True,
                                        "estimate_misalignment": True}, S4_NAMES)
    print("| S4 consumer, cross+mu (tests/test_c_kalman.py), 10 s | " + " | ".join(f"{r[k]:.1e}" for k in cols) + " |")
    for seed, heading in ((1, 45.0), (2, 45.0), (3, 0.0), (4, 120.0)):
        sim = simulate("S1", heading_deg=heading, grade="paper", duration_s=5, rate_hz=100, seed=seed)
        r = compare(sim.master, sim.slave, {"grade": "paper", "passes": 1, **AXIS_OPTIONS}, ("bias_acc_mps2",))
        print(f"| S1 paper, every option (M not determined), seed {seed}, heading {heading:g} deg, 5 s, b_a | "
              + " | ".join(f"{r[k]:.1e}" for k in cols) + " |")


if __name__ == "__main__":
    main()
