"""aligner.core.grades: one SensorGrade per grade; the estimators' noise and prior and the
simulator's draw read it. Equalities are exact (the same float operations) or to float
rounding (rel 1e-12) where a unit conversion is recomputed by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from aligner.core import grades as G
from aligner.estimators.kalman.noise import grade_noise
from aligner.sim.simulator import simulate


def test_densities_magnitudes_and_the_kalman_prior():
    paper = G.grade("paper")
    n_acc, n_gyro = paper.densities(100.0)              # per-sample std / sqrt(rate)
    np.testing.assert_allclose(n_acc, 1e-4 / 10, rtol=1e-12)
    np.testing.assert_allclose(n_gyro, 1e-7 / 10, rtol=1e-12)
    assert paper.bias_magnitude() == (0.003, 8e-6) and paper.smallest_bias() == (0.001, 1e-6)
    nav = G.grade("navigation")
    np.testing.assert_allclose(nav.densities()[1], 0.002 * math.pi / 180 / 60, rtol=1e-12)
    g = grade_noise("tactical", 100.0)
    tac = G.grade("tactical")
    assert np.array_equal(g["vrw_mps_rts"], tac.densities()[0])
    assert np.array_equal(g["bias_gyro_radps"], np.full(3, tac.bias_magnitude()[1]))
    with pytest.raises(ValueError, match="needs the sample rate"):
        paper.densities()
    with pytest.raises(ValueError, match="unknown grade 'military'"):
        G.grade("military")


def test_the_simulator_draws_from_the_grade():
    rng = np.random.default_rng(3)
    b = G.grade("consumer").draw_bias("acc", rng)
    assert np.all((np.abs(b) >= 50 * G.MG_MPS2) & (np.abs(b) <= 80 * G.MG_MPS2))
    sim = simulate("S1", grade="paper", duration_s=1.0, seed=1)
    assert np.array_equal(sim.truth.bias_acc_mps2, G.grade("paper").draw_bias("acc", rng))   # fixed
    ind = simulate("S1", grade="industrial", duration_s=1.0, seed=1).truth.params
    assert ind["gm_tau_s"] == 100.0 and np.allclose(ind["gm_sigma_gyro_radps"], 0.5 * G.DEG_PER_H_RADPS)


def test_noise_densities_explicit_values_win_per_channel():
    n_acc, n_gyro = G.noise_densities("tactical", 100.0, arw_rad_rts=1e-5)
    assert np.array_equal(n_gyro, np.full(3, 1e-5))
    assert np.array_equal(n_acc, G.grade("tactical").densities()[0])
    assert G.noise_densities(None, 100.0) == (None, None)
    with pytest.raises(ValueError, match="must be > 0"):
        G.noise_densities(None, 100.0, vrw_mps_rts=0.0)
