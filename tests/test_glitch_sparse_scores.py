"""The glitch screen's scores computed only where they can matter (aligner.records.glitches
axis_scores_at, combined_scores with a level): the same numbers as the whole record's, bit
for bit, on the rows computed, and the combined score exact above the level and at or below
it elsewhere, on noise with spikes, bursts and quiet (zero) stretches."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.records import glitches as G


def _series(rng, n, kind):
    x = rng.normal(size=(n, 3)) * 1e-3
    if kind == "held":                      # a stream holding its values between updates
        x = np.repeat(x[::4], 4, axis=0)[:n]
    spikes = rng.integers(0, n, 4)
    x[spikes] += rng.normal(size=(4, 3)) * 2e-2
    x[n // 2:n // 2 + 3, 1] += 5e-2         # a burst
    return x


@pytest.mark.parametrize("n", [300, 1200, 6001])
@pytest.mark.parametrize("kind", ["noise", "held"])
def test_axis_scores_at_is_axis_scores_bit_for_bit(n, kind):
    rng = np.random.default_rng(n + len(kind))
    x = _series(rng, n, kind)
    floor = np.array([1e-6, 2e-6, 1e-6])
    full = G.axis_scores(x, floor)
    for rows in (np.array([0, 1, 5, n // 2, n - 1]), np.sort(rng.choice(n, 7, replace=False)),
                 np.arange(n // 3, n // 3 + 40), np.array([], dtype=int), np.array([n - 3, n - 2])):
        got = G.axis_scores_at(x, floor, rows)
        assert got.shape == (len(rows), 3)
        assert np.array_equal(got.view(np.int64), full[rows].view(np.int64)), rows


@pytest.mark.parametrize("kind", ["noise", "held"])
@pytest.mark.parametrize("third", ["none", "diff", "other"])
@pytest.mark.parametrize("level", [G.TAIL_LEVEL, 6.0])
def test_combined_scores_are_exact_above_the_level(kind, third, level, monkeypatch):
    """At the screen's level (rows enough that the whole record is scored) and a higher one
    (few rows: slices scored)."""
    rng = np.random.default_rng(7 if kind == "noise" else 8)
    n = 6001
    own = _series(rng, n, kind)                # its spikes and burst are its own: not in ref, other
    base = own.copy()
    base[np.abs(own - np.median(own, axis=0)) > 1e-2] = 0.0
    ref = base + rng.normal(size=(n, 3)) * 1e-4
    ref[rng.integers(0, n, 10)] += 3e-2    # spikes of the other sensor
    other = base + rng.normal(size=(n, 3)) * 2e-4
    mine = G.axis_scores(own, 1e-6)
    also = {"none": None, "diff": "diff", "other": (own - other, 1e-6)}[third]
    full = G.combined_scores(mine, own - ref, 1e-6, also)
    lengths = []
    scored = G.axis_scores

    def spy(x, floor, memo=None, level=None):
        lengths.append(len(x))
        return scored(x, floor, memo, level)

    monkeypatch.setattr(G, "axis_scores", spy)
    sparse = G.combined_scores(mine, own - ref, 1e-6, also, level)
    monkeypatch.setattr(G, "axis_scores", scored)
    if level > G.TAIL_LEVEL:
        assert lengths and max(lengths) < n                  # scored on slices, not the whole record
    above = full > level
    assert above.sum() >= 3                                   # the test sees rows above the level
    assert np.array_equal(sparse[above].view(np.int64), full[above].view(np.int64))
    assert np.all(sparse[~above] <= level)
    # the reference formula (scores()) for the whole record
    ref_s = G.row_max(np.minimum(mine, G.axis_scores(own - ref, 1e-6)))
    if third == "diff":
        ref_s = np.minimum(ref_s, G.row_max(G.axis_scores(own - ref, 1e-6)))
    elif third == "other":
        ref_s = np.minimum(ref_s, G.row_max(G.axis_scores(own - other, 1e-6)))
    assert np.array_equal(full.view(np.int64), ref_s.view(np.int64))
