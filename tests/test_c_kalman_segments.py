"""The Python and C Kalman filters on a record of several segments (aligner.estimators.segments: every segment_s), with either propagation model.

The two filters make the same model on one segment (tests/test_c_kalman.py: 1e-9 relative
on every epoch); what differs on a record of several segments is how the segments are
joined (aligner.estimators.kalman.method.estimate_segment): the Python filter carries the
earlier segments' estimate into the next one (its IMU corrected by that estimate from the
start, the unknowns' covariance block from it), the C filter starts every segment from the
settings' prior and the segments are combined by information. Under the interval model
(propagation "update") the estimate moves with that linearisation point by as much as the
model change itself, so the two joins do not give one answer there. Joined the same way
(carry=False: the Python filter as the C one), they agree as on one segment.
"""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman.method import estimate_record
from aligner.sim.simulator import simulate

#: the one-segment bound (tests/test_c_kalman.py AGREE: 1e-9 relative, the figure the C
#: runtime is held to). Each segment is a one-segment run of the two filters; the
#: combination is the same arithmetic on both sides (information sums of similar-sized
#: positive definite blocks, condition ~1 between them), so their 1e-9 carries through:
#: measured 3e-14 (update) and 8e-14 (step) on the biases, 1e-14 on the sigmas
AGREE = 1e-9
#: 60 s in 15-s segments: four segments, three joins (each segment starts a new INS and
#: ends with the steps after its last update)
SEGMENT_S = 15.0


@pytest.fixture(scope="module")
def s4_paper():
    return simulate("S4", heading_deg=30.0, grade="paper", duration_s=60.0, seed=2)


def _run(sim, propagation, carry, **kw):
    s = KalmanSettings.from_kwargs(grade="paper", segment_s=SEGMENT_S, propagation=propagation, **kw)
    return estimate_record(sim.master, sim.slave, s, carry=carry)


def _gap(a, b):
    """(largest relative difference of the final biases, of their sigmas, of the biases in
    units of a's sigma) between two results."""
    rel, sig, pull = 0.0, 0.0, 0.0
    for k in ("bias_acc_mps2", "bias_gyro_radps"):
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        sx, sy = np.asarray(getattr(a, "sigma_" + k)), np.asarray(getattr(b, "sigma_" + k))
        rel = max(rel, float(np.max(np.abs(x - y) / np.abs(x))))
        sig = max(sig, float(np.max(np.abs(sx - sy) / sx)))
        pull = max(pull, float(np.max(np.abs(x - y) / sx)))
    return rel, sig, pull


@pytest.mark.slow
@pytest.mark.parametrize("propagation", ["update", "step"])
def test_python_and_c_agree_on_several_segments_joined_alike(s4_paper, propagation):
    py = _run(s4_paper, propagation, False, ins="streaming")
    c = _run(s4_paper, propagation, None, backend="c")
    assert len(c.segments) == len(py.segments) == 4
    rel, sig, pull = _gap(py, c)
    carried = _run(s4_paper, propagation, None, ins="streaming")
    print(f"\n{propagation}: Python joined as C vs C: biases {rel:.1e} relative, sigmas {sig:.1e}; "
          f"Python carrying the prior vs C: {_gap(carried, c)[2]:.1e} sigma")
    assert rel < AGREE and sig < AGREE, (rel, sig)
    # the join is what separates the backends' default runs: far more than the filters' own
    # difference (measured 9.6e-3 sigma with "update", 1.3e-3 with "step", against < 2e-10)
    assert _gap(carried, c)[2] > 1e3 * max(pull, AGREE)


def test_the_c_filter_refuses_to_carry_a_prior(s4_paper):
    with pytest.raises(ValueError, match="does not carry"):
        _run(s4_paper, "update", True, backend="c")
