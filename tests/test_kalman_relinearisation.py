"""The Kalman filter's relinearisation passes (docs/methods/kalman.md, "Relinearisation"):
a later pass moves the linearisation point only, its prior keeping its mean, in the
Python filter and the C filter alike (aligner_kf_config_t.prior_at_zero)."""
from __future__ import annotations

import numpy as np
import pytest

import aligner
from aligner.sim.simulator import simulate


def _z(res, sim) -> np.ndarray:
    """(estimate - truth) / sigma of the six biases."""
    d = res.to_dict()
    est = np.r_[d["bias_acc_mps2"], d["bias_gyro_radps"]]
    sig = np.r_[d["sigma_bias_acc_mps2"], d["sigma_bias_gyro_radps"]]
    return (est - np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]) / sig


@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_second_pass_does_not_take_the_first_ones_estimate_for_prior_information(backend):
    """Consumer-grade biases (gyro up to 20 deg/s) in straight level flight, the mounting
    misalignment estimated: its tilt trades against the accelerometer's x and y biases and
    the record does not determine it, so the first pass's value of it says nothing. The
    default's two passes (the misalignment estimated) must leave it to the prior: every
    bias within 4 sigma of the truth (a Gaussian error beyond 4 sigma on one of six axes:
    P = 4e-4). With the second pass's prior centred at the first pass's estimate this record
    gave 96 sigma on the accelerometer's z axis and 21 on its y axis."""
    sim = simulate("S2", heading_deg=0, grade="consumer", duration_s=60, rate_hz=100, seed=2)
    kw = {"backend": "c"} if backend == "c" else {}
    res = aligner.estimate(sim.master, sim.slave, method="kalman", estimate_misalignment=True, **kw)
    assert res.extra["passes"] >= 2
    z = _z(res, sim)
    assert np.all(np.abs(z) < 4.0), z


def test_the_c_filter_runs_its_passes_as_the_python_one():
    """The same record and settings through both filters, the Python one with the C
    runtime's strapdown (ins="streaming"): the same estimates and sigmas to 1e-9 of the
    sigma (rounding only: tests/test_c_kalman.py's bound), the later passes included, and the
    same number of passes (the stopping rule sees the same moves)."""
    sim = simulate("S2", heading_deg=0, grade="consumer", duration_s=30, rate_hz=100, seed=2)
    runs = [aligner.estimate(sim.master, sim.slave, method="kalman", estimate_misalignment=True, **kw).to_dict()
            for kw in ({"ins": "streaming"}, {"backend": "c"})]
    assert runs[0]["extra"]["passes"] == runs[1]["extra"]["passes"] >= 2
    assert runs[0]["extra"]["passes_converged"] == runs[1]["extra"]["passes_converged"]
    for key in ("bias_acc_mps2", "bias_gyro_radps"):
        sig = np.asarray(runs[0]["sigma_" + key])
        assert np.all(np.abs(np.subtract(runs[0][key], runs[1][key])) <= 1e-9 * sig), key
        assert np.allclose(runs[0]["sigma_" + key], runs[1]["sigma_" + key], rtol=1e-9, atol=0), key


def _z_mu(res, sim) -> np.ndarray:
    """(estimate - truth) / sigma of the six biases and the misalignment."""
    d = res.to_dict()
    est = np.r_[d["extra"]["filter_misalignment_rad"]]
    return np.r_[_z(res, sim), (est - np.asarray(sim.truth.params["misalignment_rad"])) / d["sigma_misalignment_rad"]]


@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_pass_keeps_the_misalignment_a_state(backend):
    """Paper-grade IMU, gyro bias 1e-7 rad/s, no mounting misalignment, the misalignment
    estimated with priors measured from the record, one pass. The misalignment stays a
    state through the pass's feedbacks: fed back into the IMU's rotation every second, as
    the filter did before, it took out second-order terms of the residual the biases had
    absorbed, and this record diverged (NIS 2.7e8, accelerometer biases of 7 m/s^2). Every
    bias and mu within 4 sigma (P = 1e-3 for nine Gaussian errors)."""
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=60, rate_hz=100, seed=1,
                   bias_gyro_radps=[1e-7] * 3)
    kw = {"backend": "c"} if backend == "c" else {}
    res = aligner.estimate(sim.master, sim.slave, method="kalman", estimate_misalignment=True, passes=1, **kw)
    z = _z_mu(res, sim)
    assert np.all(np.abs(z) < 4.0), z


@pytest.mark.parametrize("backend", ["python", "c"])
def test_the_automatic_passes_go_on_until_they_settle(backend):
    """A 6-mrad mounting misalignment on a paper-grade record under rotation (S3): two
    passes leave mu z 12 sigma off (passes=2 below), so the automatic passes go on until a
    pass moves no estimate by more than AUTOMATIC_PASS_CHANGE_SIGMA of its sigma (here the
    fourth), and every bias and mu is then within 4 sigma (P = 1e-3)."""
    from aligner.estimators.kalman.filter import AUTOMATIC_MAX_PASSES, AUTOMATIC_PASS_CHANGE_SIGMA

    sim = simulate("S3", heading_deg=0, grade="paper", duration_s=60, rate_hz=100, seed=0,
                   misalignment_rad=[0.004, -0.003, 0.006])
    kw = {"backend": "c"} if backend == "c" else {}
    res = aligner.estimate(sim.master, sim.slave, method="kalman", estimate_misalignment=True, grade="paper", **kw)
    assert 2 < res.extra["passes"] < AUTOMATIC_MAX_PASSES and res.extra["passes_converged"] is True
    assert res.extra["pass_changes_sigma"][-1] <= AUTOMATIC_PASS_CHANGE_SIGMA
    z = _z_mu(res, sim)
    assert np.all(np.abs(z) < 4.0), z
    two = aligner.estimate(sim.master, sim.slave, method="kalman", estimate_misalignment=True, grade="paper",
                           passes=2, **kw)
    assert np.max(np.abs(_z_mu(two, sim))) > 4.0        # what the rule's later passes mend


def test_passes_that_do_not_settle_are_said():
    """A tactical-grade record in level flight with the misalignment estimated and nothing
    told: the mounting tilt and the accelerometer biases trade, and the passes move the
    estimate by about a sigma each, not settling (whether the cap or the growth rule then
    ends them is not asserted). The result says so (extra passes_converged False,
    passes_note) and estimate() warns with it, naming the record."""
    from aligner.records.plausibility import PlausibilityWarning

    sim = simulate("S1", heading_deg=0, grade="tactical", duration_s=60, rate_hz=100, seed=0)
    with pytest.warns(PlausibilityWarning, match="may depend on where it was linearised"):
        res = aligner.estimate(sim.master, sim.slave, method="kalman", estimate_misalignment=True)
    assert res.extra["passes_converged"] is False and res.extra["passes"] >= 3
    assert "did not settle" in res.extra["passes_note"]
