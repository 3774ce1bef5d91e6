"""The Python Kalman filter's work formed for many feedback segments at once
(aligner.estimators.kalman.blocks.UpdateMatrices) and its steps on inputs in place
(aligner.estimators.kalman.steps.ModelSteps.into): the same bits as per segment and as the
two-call path."""
from __future__ import annotations

import numpy as np
import pytest
from aligner.generated.kalman_state import LEVER, N_STATE

from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman import blocks as KB
from aligner.estimators.kalman import filter as KF
from aligner.estimators.kalman import steps as KS
from aligner.estimators.kalman.model import measurement_jacobians
from aligner.sim.simulator import simulate


def test_the_rate_enters_only_the_lever_arm_columns_of_h():
    """What lets the filter form the H of all its updates before the slave's corrections
    are known: the corrected rate changes no entry of H outside the lever-arm columns
    (compared to the bit), while it does change those."""
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=20.0, seed=3)
    ks = np.arange(5, 2000, 10)
    rng = np.random.default_rng(7)
    parts = ["velocity", "attitude", "position"]
    other = np.ones(N_STATE, dtype=bool)
    other[LEVER] = False
    for form in ("rotvec", "euler"):
        h0 = measurement_jacobians(parts, form, sim.master.nav, ks, np.zeros((len(ks), 3)))
        h1 = measurement_jacobians(parts, form, sim.master.nav, ks, 0.3 * rng.normal(size=(len(ks), 3)))
        assert np.array_equal(h0[:, :, other], h1[:, :, other])
        assert not np.array_equal(h0[:, :, LEVER], h1[:, :, LEVER])


def test_the_filter_is_the_same_to_the_bit_whatever_the_updates_formed_at_once(monkeypatch):
    """A 60-s record (600 updates, 60 feedback segments): the H of 2000 updates formed at
    once (all of them) and of one segment's at a time give the same filter to the bit (each
    entry of H is an elementwise expression of its own epoch's inputs)."""
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=60.0, seed=21)
    at_once = KF.run(sim.master, sim.slave, KalmanSettings(grade="paper"))
    monkeypatch.setattr(KB, "BLOCK_UPDATES", 1)
    per_segment = KF.run(sim.master, sim.slave, KalmanSettings(grade="paper"))
    assert len(at_once.t_s) == 601
    for name in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps", "nis",
                 "P_final", "innovations_white"):
        assert np.array_equal(getattr(at_once, name), getattr(per_segment, name), equal_nan=True), name


def test_the_steps_on_inputs_in_place_are_the_two_call_path_to_the_bit(monkeypatch):
    """ModelSteps.into (the compiled model steps on the master inputs where they lie, the
    rows written into the pass's arrays) against the path it stands for where it is not
    taken (Phi, Qd formed, then the steps by them; rows copied in): the same filter to the
    bit, as the one compiled call's results are the two calls' (c/aligner_filter_steps.h)."""
    if KS.library() is None:
        pytest.skip("no C compiler: the filter steps cannot be built")
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=30.0, seed=5)
    in_place = KF.run(sim.master, sim.slave, KalmanSettings(grade="paper"))
    monkeypatch.setattr(KS.ModelSteps, "into", lambda self, *args: None)
    two_calls = KF.run(sim.master, sim.slave, KalmanSettings(grade="paper"))
    assert in_place.arithmetic == two_calls.arithmetic == "compiled"
    assert len(in_place.t_s) == 301
    for name in ("t_s", "bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps", "nis",
                 "P_final", "innovations_white", "feedback_at_s"):
        assert np.array_equal(getattr(in_place, name), getattr(two_calls, name), equal_nan=True), name
