"""The glitch screen's scores with a level (aligner.records.glitches.axis_scores(level=...),
running_ranks.compiled_level_axis_scores): exact above the level, at or below it elsewhere, and
the screen's glitches, counts and cleaned record the same bits as with every score exact."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import aligner
from aligner.records import glitches as G
from aligner.records import running_ranks as R
from tests.compiled_helpers import built_library


def _series(kind: str, n: int, rng) -> np.ndarray:
    x = rng.normal(size=(n, 3)) * rng.choice([1e-3, 1.0, 1e3])
    if kind == "quantised":          # residuals with exact zeros and ties
        x = np.round(x * 4.0) / 4.0
    elif kind == "spikes":
        x[rng.integers(0, n, 10)] += 50.0 * np.abs(x).max()
    elif kind == "quiet_then_loud":  # the column's levels far from the quiet half's ranks
        x *= np.where(np.arange(n) < n // 2, 0.01, 1.0)[:, None]
    elif kind == "held":             # a stream held between updates: most residuals 0
        x = np.repeat(rng.normal(size=(n // 5 + 1, 3)), 5, axis=0)[:n]
    elif kind == "smooth":           # a noise-free motion: every score far above the level
        t = np.arange(n)[:, None] * 0.01
        x = np.sin(t * np.array([1.0, 2.0, 3.0])) + 1e-3 * t ** 3
    return x


@pytest.mark.parametrize("kind", ["gaussian", "quantised", "spikes", "quiet_then_loud", "held", "smooth"])
def test_level_scores_are_exact_above_the_level_and_bound_below_it(kind):
    """On every sample whose exact score (the level-less path: the running ranks of every
    sample) is above the level, the same bits; on every other sample a number at or below
    the level and at or above the exact score (an upper bound). The smooth record has more
    samples above the level than the selections pay for: its columns take the running
    ranks whole (the same bits everywhere)."""
    built_library(R)
    rng = np.random.default_rng(7)
    for trial in range(12):
        n = int(rng.integers(203, 2500))
        x = _series(kind, n, rng)
        floor = rng.choice([1e-8, 1e-3]) * np.ones(3) if trial % 2 else 1e-6
        full = G.axis_scores(x, floor)
        for level in (0.5, G.TAIL_LEVEL, 6.0):
            got = G.axis_scores(x, floor, level=level)
            above = full > level
            assert np.array_equal(got[above], full[above]), (trial, level)
            assert np.all(got[~above] <= level) and np.all(got[~above] >= full[~above]), (trial, level)
            if kind == "smooth":
                assert np.array_equal(got, full)


def test_without_the_compiled_helper_every_score_is_exact(monkeypatch):
    """The numpy path (no compiler) ignores the level: every score exact, which the level's
    promise allows; a floor of 0 (no positive divisor for the bound) takes the exact path too."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(900, 3))
    full = G.axis_scores(x, 1e-6)
    assert np.array_equal(G.axis_scores(x, 0.0, level=G.TAIL_LEVEL), G.axis_scores(x, 0.0))
    monkeypatch.setattr(R, "library", lambda: None)
    assert np.array_equal(G.axis_scores(x, 1e-6, level=G.TAIL_LEVEL), full)


def test_the_level_is_the_tail_level_only_above_it():
    assert G.level_of(G.threshold_sigma(6000, 1e-3)) == G.TAIL_LEVEL
    assert G.level_of(3.0) is None and G.Z_ISOLATED > G.TAIL_LEVEL


def _spiked_record(seed: int, master_imu: bool):
    sim = aligner.simulate(scenario="S4", grade="paper", seed=seed, duration_s=10)
    m, s = sim.master, sim.slave
    w, f = s.w_ib_b_radps.copy(), s.f_b_mps2.copy()
    w[300, 2] += 10.0
    f[610:612, 0] -= 500.0
    r, v = m.nav.rpy_rad.copy(), m.nav.v_ned_mps.copy()
    r[450, 0] += 0.5
    v[800:803, 1] += 1.0
    nav = dataclasses.replace(m.nav, rpy_rad=r, v_ned_mps=v)
    imu = m.imu
    if imu is not None and master_imu:
        wm = imu.w_ib_b_radps.copy()
        wm[700, 1] = 3.0
        imu = dataclasses.replace(imu, w_ib_b_radps=wm)
    return dataclasses.replace(m, nav=nav, imu=imu if master_imu else None), dataclasses.replace(s, w_ib_b_radps=w,
                                                                                                 f_b_mps2=f)


@pytest.mark.parametrize("master_imu", [True, False])
@pytest.mark.parametrize("seed", [1, 2])
def test_the_screen_is_the_same_bits_with_every_score_exact(monkeypatch, seed, master_imu):
    """screen with its scores exact only above TAIL_LEVEL (level_of) and with every score
    exact (level_of giving None): the same glitches (times, sizes, peaks) and the same
    cleaned master and slave bit for bit, on records with spikes in every stream."""
    built_library(R)
    m, s = _spiked_record(seed, master_imu)
    fast = G.screen(m, s)
    assert len(fast.glitches) >= 4
    monkeypatch.setattr(G, "level_of", lambda z: None)
    exact = G.screen(m, s)
    assert [g.to_dict() for g in fast.glitches] == [g.to_dict() for g in exact.glitches]
    for a, b in ((fast.slave, exact.slave), (fast.master.nav, exact.master.nav), (fast.master.imu, exact.master.imu)):
        if a is None:
            assert b is None
            continue
        for field in dataclasses.fields(a):
            va, vb = getattr(a, field.name), getattr(b, field.name)
            if isinstance(va, np.ndarray):
                assert va.tobytes() == vb.tobytes(), field.name


def test_an_infinity_takes_the_numpy_path_with_a_level():
    """An infinity in x makes a residual NaN (inf - inf): the compiled call says so and the
    numpy path gives the scores, every one as without a level."""
    built_library(R)
    x = np.random.default_rng(5).normal(size=(900, 3))
    x[400:405, 1] = np.inf
    assert R.compiled_level_axis_scores(R.library(), np.ascontiguousarray(x.T), 9, 4, 201, 100, 180, G.MAD_TO_SIGMA,
                                        G.UPPER_TO_SIGMA, np.full(3, 1e-6), 4, G.TAIL_LEVEL) is None
    assert np.array_equal(G.axis_scores(x, 1e-6, level=G.TAIL_LEVEL), G.axis_scores(x, 1e-6), equal_nan=True)
