"""Every method on a record as it comes from a vehicle: Unix-epoch stamps, +-0.3 ms
jitter on both streams, the master at 50 Hz beside a 100-Hz slave, 25 dropped slave
samples and a 1.5-s slave gap (benchmarks/accuracy_real_like.py, REAL_LIKE), against
the same record clean (same seed: the same biases and noise draws).

For each method and two grades: |estimate - truth| <= 3 sigma on every bias axis, and
the sigma ratio real-like / clean (per unit of the noise density each estimate
measured) within ALLOWANCE (5 %) of what the lost time and the restart at the gap
explain (the clean record's two segments estimated alone and combined; sqrt(60 / 58.5)
for a sigma proportional to 1 / sqrt(time)); the derivation and the allowance are in
the benchmark's docstring, which prints the same comparison as a table."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aligner.sim.simulator import simulate
from benchmarks import accuracy_real_like as table

REPO = Path(__file__).resolve().parent.parent


def test_the_real_like_record_is_what_the_table_says():
    """The record's features, counted (no estimator involved)."""
    sim = simulate(table.SCENARIO, grade="paper", duration_s=table.DURATION_S, rate_hz=table.RATE_HZ, seed=1,
                   **table.REAL_LIKE)
    s, m = sim.slave, sim.master
    assert s.time_origin_s == m.time_origin_s == 1_700_000_000
    gap_samples = int(round(table.GAP[1] * table.RATE_HZ)) - 1        # strictly inside the gap
    assert len(s.t_s) == 6001 - table.DROPS - gap_samples
    assert len(m.nav.t_s) == 3001                                     # 50 Hz over 60 s
    steps = np.diff(s.t_s)
    assert np.sum(steps > 0.015) == table.DROPS + 1                   # 25 double steps and the gap
    assert abs(steps.max() - table.GAP[1]) < 2 * table.REAL_LIKE["slave_jitter_s"]
    jit = np.diff(m.nav.t_s) - 0.02
    assert np.abs(jit).max() < 2 * table.REAL_LIKE["master_jitter_s"] and np.abs(jit).max() > 0
    # the lost-time ratio of the docstring
    assert table.LOST_TIME_RATIO == pytest.approx(np.sqrt(60 / 58.25))


@pytest.mark.slow
@pytest.mark.parametrize("grade", table.GRADES)
@pytest.mark.parametrize("method", table.METHODS)
def test_real_like_record_estimates_like_the_clean_one(method, grade):
    c = table.compare(method, grade, seed=1)
    print("\n" + table.row(c))
    z = c["z_real"]
    assert np.all(np.abs(z) <= 3), f"{method} {grade}: (estimate - truth) / sigma = {np.round(z, 2)}"
    q = c["ratio"] / c["expected"]
    assert np.all(q <= table.ALLOWANCE) and np.all(q >= 1 / table.ALLOWANCE), (
        f"{method} {grade}: sigma ratio real-like / clean per noise density {np.round(c['ratio'], 3)} against "
        f"the expected {np.round(c['expected'], 3)} (two segments of the clean record)")
    # the record's features reported: two segments, the 25 drop-outs bridged
    res = c["result_real"]
    assert len([g for g in res.segments if g.get("used", True)]) == 2
    assert res.samples_bridged == table.DROPS
