"""The Python Kalman filter's feedback segments many at a time in one compiled call
(aligner.estimators.kalman.segment_runs, c/aligner_kalman_segments.c) against the filter's
own loop, which makes every segment where the library cannot be built: the same filter to
the bit (exact comparisons: the compiled call makes the loop's statements in its order),
whether it makes all the segments after the first or hands some back to the loop."""
from __future__ import annotations

import re

import numpy as np
import pytest

from aligner.core.cbuild import source_dir
from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman import filter as KF
from aligner.estimators.kalman import segment_runs as SR
from aligner.runtime import streaming
from aligner.sim.simulator import simulate

NAMES = ("t_s", "bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps", "nis",
         "innovations_white", "P_final", "feedback_at_s")


C_DIR = source_dir("aligner.csrc")


def _defines(name: str) -> dict[str, float]:
    """The numeric #defines of c/NAME."""
    text = (C_DIR / name).read_text()
    return {k: float(v) for k, v in re.findall(r"^#define\s+(\w+)\s+([-+0-9.eE]+)\s*$", text, re.M)}


def test_the_c_constants_are_the_pythons():
    """The constants the compiled segments share with the Python side, written twice (C
    cannot import them): the block of IMU steps, the measurement part codes, the
    corrections' length, the quaternion series' switch points."""
    h, c = _defines("aligner_kalman_segments.h"), _defines("aligner_kalman_segments.c")
    ins = _defines("aligner_ins.c")         # the quaternion functions the segments call
    assert h["ALIGNER_SEGMENTS_MAX_STEPS"] == SR.MAX_STEPS == KF.BLOCK_STEPS
    assert {"velocity": h["ALIGNER_SEGMENTS_VELOCITY"], "attitude": h["ALIGNER_SEGMENTS_ATTITUDE_ROTVEC"]} \
        == SR.PART_CODES
    assert c["NCORR"] == SR.N_CORR
    assert (ins["QUAT_SERIES_N2"], ins["QUAT_TAYLOR_N2"]) == (streaming.QUAT_SERIES_N2, streaming.QUAT_TAYLOR_N2)


def _needs_library():
    if SR.library() is None:
        pytest.skip("no C compiler: the compiled segments cannot be built")


def _same(a, b):
    for name in NAMES:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.passes == b.passes and a.arithmetic == b.arithmetic


def _made(monkeypatch):
    """A list the number of segments of each compiled run is appended to."""
    made = []
    run = SR.SegmentRuns.run

    def counted(self, *args):
        out = run(self, *args)
        made.append(out[0])
        return out

    monkeypatch.setattr(SR.SegmentRuns, "run", counted)
    return made


@pytest.mark.parametrize("measurements", ["velocity+attitude", "velocity", "attitude"])
def test_the_compiled_segments_are_the_loop_to_the_bit(monkeypatch, measurements):
    """A 40-s record (40 feedback segments) with the compiled segments and with the loop alone."""
    _needs_library()
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=40.0, seed=3)
    s = KalmanSettings(grade="paper", measurements=measurements)
    made = _made(monkeypatch)
    compiled = KF.run(sim.master, sim.slave, s)
    assert sum(made) == 39 * compiled.passes       # every segment but each pass's first
    monkeypatch.setattr(SR, "prepare", lambda **kwargs: None)
    loop = KF.run(sim.master, sim.slave, s)
    _same(compiled, loop)


def test_segments_handed_back_to_the_loop_keep_the_bits(monkeypatch):
    """The compiled call stopping every third segment (as where one would raise or take
    another path): the loop makes that one from the state the call leaves, then hands the
    rest back; the same filter to the bit as the loop alone, two relinearisation passes."""
    _needs_library()
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=30.0, seed=8)
    s = KalmanSettings(grade="paper", passes=2)
    lib = SR.library()
    full = lib.aligner_kalman_segments

    def stopping(n_seg, *args):
        return full(min(n_seg, 2), *args)

    monkeypatch.setattr(lib, "aligner_kalman_segments", stopping)
    made = _made(monkeypatch)
    handed = KF.run(sim.master, sim.slave, s)
    assert made and max(made) == 2 and handed.passes == 2
    monkeypatch.setattr(SR, "prepare", lambda **kwargs: None)
    loop = KF.run(sim.master, sim.slave, s)
    _same(handed, loop)


def test_runs_the_compiled_segments_do_not_make_are_the_loops(monkeypatch):
    """Settings the compiled call does not make as the loop does (a misalignment state, the
    position measurement, the propagation per measurement interval) leave it untaken."""
    _needs_library()
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=10.0, seed=4)
    made = _made(monkeypatch)
    for s in (KalmanSettings(grade="paper", estimate_misalignment=True),
              KalmanSettings(grade="paper", measurements="velocity+position"),
              KalmanSettings(grade="paper", propagation="update")):
        out = KF.run(sim.master, sim.slave, s)
        assert np.all(np.isfinite(out.bias_gyro_radps[-1]))
    assert made == []
