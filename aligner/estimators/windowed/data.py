"""The windowed estimator's data: the master's kinematics and prepare (slave INS errors as WindowedData).

prepare runs the slave INS against the master (aligner.records.slave_ins.slave_errors),
lays the per-epoch and midpoint columns the model reads (aligner.estimators.windowed.model,
NODE) and whitens the steps with the given or estimated noise.
"""
from __future__ import annotations

import numpy as np

from ...core import columns as C
from ...core import earth
from ...core.data import ImuData, MasterData
from ...core.rotations import attitude_at_midpoints, dcm_from_euler
from ...core.samples import at_epochs, at_midpoints, derivative, derivative_t, is_uniform
from ...records.gaps import bridged_step_variance
from ...records.slave_ins import slave_errors
from .model import NODE_SIZE, WindowedData
from .noise import estimate_noise, set_noise
from .solve import with_node_pre


def master_kinematics(master: MasterData, t_s: np.ndarray, samples: str, gravity: str = "wgs84"):
    """The master's body specific force f (m/s^2) and rate w_ib_b (rad/s) at the epochs
    t_s, instant values, with their first and second time derivatives: a dict of (N, 3)
    arrays f, f1, f2, w, w1, w2 (body axes). From the master IMU when it has one (sample
    meaning `samples`), otherwise from its navigation solution (the inverse of the
    mechanization with velocity and attitude rates by 4th-order central differences)."""
    t_s = np.asarray(t_s, dtype=float)
    if is_uniform(t_s):
        dt = float(np.median(np.diff(t_s)))
        derivative_of = lambda x: derivative(x, dt)  # noqa: E731
    else:                                            # jitter, bridged drop-outs: the real steps
        derivative_of = lambda x: derivative_t(t_s, x)  # noqa: E731
    if master.imu is not None:
        t_imu = np.asarray(master.imu.t_s, dtype=float)
        f = at_epochs(master.imu.f_b_mps2, samples, order=4, t_s=t_imu)
        w = at_epochs(master.imu.w_ib_b_radps, samples, order=4, t_s=t_imu)
    else:
        nav = master.nav
        c = dcm_from_euler(nav.rpy_rad)
        v = nav.v_ned_mps
        w_ie = earth.earth_rate_ned_radps(nav.lat_rad)
        w_en = earth.transport_rate_ned_radps(nav.lat_rad, nav.h_m, v)
        f_n = derivative_of(v) + np.cross(2 * w_ie + w_en, v) - earth.gravity_ned_mps2(nav.lat_rad, nav.h_m, gravity)
        f = np.einsum("nji,nj->ni", c, f_n)
        # body rate w.r.t. n from dC/dt: [w_nb x] = C^T C'
        c_dot = derivative_of(c.reshape(len(c), 9)).reshape(-1, 3, 3)
        om = np.einsum("nji,njk->nik", c, c_dot)
        w_nb = 0.5 * np.stack([om[:, 2, 1] - om[:, 1, 2], om[:, 0, 2] - om[:, 2, 0],
                               om[:, 1, 0] - om[:, 0, 1]], axis=-1)
        w = w_nb + np.einsum("nji,nj->ni", c, w_ie + w_en)
    f1, w1 = derivative_of(f), derivative_of(w)
    return dict(f=f, f1=f1, f2=derivative_of(f1), w=w, w1=w1, w2=derivative_of(w1))


def prepare(master: MasterData, slave: ImuData, *, n_acc=None, n_gyro=None, need_kinematics=False,
            noise_source="given", gravity: str = "wgs84") -> WindowedData:
    """Slave INS, errors and the per-epoch CasADi inputs (see WindowedData).

    The slave's epochs may be at any steps (jitter, bridged drop-outs: every step uses its
    own; bridged flags weigh the steps, :func:`aligner.records.gaps.bridged_step_variance`); the master is resampled
    to them. n_acc (m/s/sqrt(s)), n_gyro (rad/sqrt(s)): (3,) noise densities; None:
    estimated from the record (see :func:`estimate_noise`)."""
    m, slave, _, eps, dv, dp = slave_errors(master, slave, gravity)
    # The generated residual's Rodrigues terms are if_else(|eps|^2 < 1e-6, series, exact)
    # and CasADi evaluates both branches: at eps = 0 exactly (the transfer epoch) the
    # exact branch's 1/|eps|^2 makes the Jacobian NaN. 1e-15 rad instead of 0 changes the
    # prediction by ~1e-15 of a step's noise.
    zero = np.linalg.norm(eps, axis=1) == 0.0
    eps = eps.copy()
    eps[zero, 0] = 1e-15
    t = np.asarray(slave.t_s, dtype=float)
    dt = np.diff(t)
    nav = m.nav
    n = len(t)
    # every conversion on the real steps (identical to the uniform formulas on a uniform grid)
    fs = at_epochs(slave.f_b_mps2, slave.samples, order=4, t_s=t)
    if need_kinematics:
        kin = master_kinematics(m, t, m.imu.samples if m.imu is not None else C.INSTANT, gravity)
    nodes = np.concatenate([nav.rpy_rad, nav.v_ned_mps, nav.lat_rad[:, None], nav.h_m[:, None], fs, eps, dv, dp]
                           + ([kin["w"], kin["w1"], kin["w2"], kin["f"], kin["f1"], kin["f2"]] if need_kinematics
                              else [np.zeros((n, 18))]), axis=1)
    assert nodes.shape[1] == NODE_SIZE
    # midpoints: attitude by the local fourth-order formula on SO(3) (O(h^4) to the ends),
    # the rest by the 4-point midpoint formula; eps, dv there are placeholders (the step
    # uses its stage state)
    rpy_mid = attitude_at_midpoints(nav.rpy_rad, t)
    inst = lambda x: at_midpoints(x, C.INSTANT, order=4, t_s=t)  # noqa: E731
    # (without the kinematics, their zeros at the midpoints are zeros: not interpolated)
    kin_mid = [inst(kin[k]) for k in ("w", "w1", "w2", "f", "f1", "f2")] if need_kinematics else [np.zeros((n - 1, 18))]
    mids = np.concatenate([rpy_mid, inst(nav.v_ned_mps), inst(nav.lat_rad[:, None]), inst(nav.h_m[:, None]),
                           at_midpoints(slave.f_b_mps2, slave.samples, order=4, t_s=t), inst(eps), inst(dv),
                           0.5 * (dp[:-1] + dp[1:])] + kin_mid, axis=1)
    c = dcm_from_euler(nav.rpy_rad[:-1])
    data = WindowedData(t_s=t, nodes=with_node_pre(nodes), mids=with_node_pre(mids, starts=False),
                        wsqrt=np.zeros((n - 1, 6, 6)), dt_s=dt, n_acc=None, n_gyro=None, noise_source=noise_source,  # type: ignore[arg-type]  # set_noise sets them below
                        c_bn_start=c, step_variance=bridged_step_variance(slave.bridged, slave.samples))
    if n_acc is None or n_gyro is None:
        na, ng = estimate_noise(data)
        n_acc = na if n_acc is None else n_acc
        n_gyro = ng if n_gyro is None else n_gyro
        data.noise_source = "estimated from the record (robust block sums of the step residuals)"
    set_noise(data, n_acc, n_gyro)
    return data
