"""`import aligner` stays light: the heavy libraries (scipy, casadi, matplotlib, the log
readers' libraries...) are imported by the code that uses them, not at import. The time
itself is measured in benchmarks/speed_import.py (never by a timed test); this checks the
cause deterministically: which modules a fresh interpreter holds after the import."""
from __future__ import annotations

import subprocess
import sys

import pytest

from benchmarks.speed_import import HEAVY


@pytest.mark.parametrize("module", ["aligner", "aligner.online", "aligner.cli.main"])
def test_import_loads_no_heavy_library(module):
    code = f"import sys, {module}; print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert loaded == [], f"`import {module}` loads {loaded}: import them where they are used"


def test_a_rotation_still_converts_after_the_lazy_import():
    import numpy as np

    from aligner.core.rotations import dcm_from_euler, dcm_from_rotvec, euler_from_dcm, rotvec_from_dcm

    rpy = np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(euler_from_dcm(dcm_from_euler(rpy)), rpy, rtol=0, atol=1e-15)  # float64 round trip
    phi = np.array([0.3, 0.2, -0.1])
    np.testing.assert_allclose(rotvec_from_dcm(dcm_from_rotvec(phi)), phi, rtol=0, atol=1e-15)


def test_an_estimate_from_csv_files_loads_none_of_the_scipy_it_does_not_use(tmp_path):
    # scipy.stats (~0.9 s), scipy.interpolate and the scipy.optimize / integrate they bring
    # were most of a command's fixed cost; a CSV record on one clock needs none of them
    from aligner.io.csv_writers import write_imu_csv, write_master_csv
    from aligner.sim.simulator import simulate

    sim = simulate("S1", grade="paper", duration_s=12, rate_hz=100, seed=2)
    write_master_csv(tmp_path / "m.csv", sim.master)
    write_imu_csv(tmp_path / "s.csv", sim.slave)
    unused = ("scipy.stats", "scipy.interpolate", "scipy.optimize", "scipy.integrate")
    code = ("import sys, io, contextlib; from aligner.cli.main import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
            f"    rc = main(['estimate', '--master', {str(tmp_path / 'm.csv')!r}, '--slave', {str(tmp_path / 's.csv')!r},"
            f" '--out', {str(tmp_path / 'r.json')!r}])\n"
            f"print(rc, ' '.join(sorted(set(sys.modules) & set({unused!r}))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0"], f"`aligner estimate` on CSV files loads {out[1:]} (exit code {out[0]})"
