"""What a user who installs aligner gets: the wheel holds every subpackage and the C
sources, and in a fresh venv, from a folder outside the checkout, the CLI runs every
step of the README's walk-through, the C backend included (built on first use from the
wheel's own sources)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from aligner.core import cbuild, generated_kernels, ins_kernel
from aligner.diagnostics import compiled as diagnostics_compiled
from aligner.estimators.kalman import segment_runs as kalman_segment_runs
from aligner.estimators.kalman import steps as kalman_steps
from aligner.records import running_ranks
from aligner.runtime import c_backend as CB

ROOT = Path(__file__).resolve().parent.parent


def test_tests_compile_into_their_own_folder(session_compile_cache):
    """tests/conftest.py points $ALIGNER_CACHE_DIR, and with it every compile cache
    (aligner.core.cbuild.cache_dir(): the C runtime and the windowed JIT), at the tests' own folder
    (pytest's cache of this checkout, or the session's temporary folder): nothing a test
    builds lands in the user's ~/.cache/aligner."""
    assert os.environ["ALIGNER_CACHE_DIR"] == str(session_compile_cache)
    assert cbuild.cache_dir() == session_compile_cache
    home = Path(os.path.expanduser("~")) / ".cache" / "aligner"
    assert home not in cbuild.cache_dir().parents and cbuild.cache_dir() != home


def test_every_folder_of_the_package_is_a_package():
    """setup.py finds aligner's subpackages by their __init__.py: a folder of modules
    without one would work from a checkout (namespace package) and be missing from the wheel."""
    for d in sorted(p for p in (ROOT / "aligner").rglob("*") if p.is_dir() and p.name != "__pycache__"):
        if any(d.glob("*.py")):
            assert (d / "__init__.py").is_file(), f"{d.relative_to(ROOT)} has modules but no __init__.py"


def test_c_sources_are_found_through_the_package():
    """The translation units of the runtime and of every compiled helper (the batch
    strapdown, the generated per-epoch functions, the diagnostics' loops, the Kalman
    filter's steps and its segments, the running ranks) are in the folders shipped as package data."""
    dirs = {cbuild.source_dir(p) for p in cbuild.SOURCE_PACKAGES}
    assert dirs == {ROOT / "c", ROOT / "generated" / "c"}
    helpers = (ins_kernel.SOURCES + generated_kernels.SOURCES + diagnostics_compiled.SOURCES + kalman_steps.SOURCES
               + kalman_segment_runs.SOURCES + running_ranks.SOURCES)
    for name in CB.RUNTIME_SOURCES + helpers:
        assert any((d / name).is_file() for d in dirs), name
    with pytest.raises(RuntimeError, match="no_such_source.c"):
        CB.build(["no_such_source.c"], name="nothing", out_dir=Path("/nonexistent"))


def _run(cmd, **kw):
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_runs_the_cli_and_the_c_backend(tmp_path):
    """pip wheel, a fresh venv, the wheel installed (its dependencies from the pip cache or
    the index: the slow part, ~40 s here), then every command as a user types it, in a
    folder outside the checkout, with empty aligner caches so the C library and the
    windowed method's compiled step are built from the installed files."""
    if shutil.which("gcc") is None:
        pytest.skip("the C backend needs gcc")
    t0 = time.perf_counter()
    # setuptools writes build/ and *.egg-info into the source tree: build from a copy
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info",
                                                             "__pycache__", ".pytest_cache", "*.so", "*.o"))
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(dist)])
    (wheel,) = dist.glob("aligner-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for src in (ROOT / "aligner").rglob("*.py"):
        assert f"aligner/{src.relative_to(ROOT / 'aligner').as_posix()}" in names, src
    for src in (ROOT / "generated" / "python").glob("*.py"):
        assert f"aligner/generated/{src.name}" in names, src
    for pattern, pkg in (("c/*.[ch]", "csrc"), ("generated/c/*.[ch]", "generated_c")):
        for src in ROOT.glob(pattern):
            assert f"aligner/{pkg}/{src.name}" in names, src

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    py, exe = venv / "bin" / "python", venv / "bin" / "aligner"
    _run([str(py), "-m", "pip", "install", "-q", str(wheel)])
    t_install = time.perf_counter() - t0

    work = tmp_path / "work"     # outside the checkout: nothing may come from ROOT
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ALIGNER_C_LIBRARY", "VIRTUAL_ENV")}
    env.update(ALIGNER_CACHE_DIR=str(tmp_path / "cache"), XDG_CACHE_HOME=str(tmp_path / "xdg"),
               PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    where = _run([str(py), "-c", "import aligner; print(aligner.__file__)"], cwd=work, env=env).strip()
    assert Path(where).is_relative_to(venv), where
    assert "estimate" in _run([str(exe), "--help"], cwd=work, env=env)
    d = work / "D"
    _run([str(exe), "simulate", "--duration-s", "20", "--seed", "3", "--quiet", "--out", "D"], cwd=work, env=env)
    _run([str(exe), "estimate", "--master", "D/master.csv", "--slave", "D/slave.csv", "--method", "differential",
          "--set", "backend=c", "--out", "D/r.json"], cwd=work, env=env)
    _run([str(exe), "estimate", "--master", "D/master.csv", "--slave", "D/slave.csv", "--method", "windowed",
          "--out", "D/w.json"], cwd=work, env=env)
    # the other commands: the demo with its figures, observability, and qdr if the
    # real-data set is on this machine
    _run([str(exe), "demo", "--out", "demo", "--headings", "0", "--duration-s", "10"], cwd=work, env=env)
    assert (work / "demo" / "bias_gyro.png").stat().st_size > 10_000
    assert "unobservable" in _run([str(exe), "observability", "--scenario", "S1", "--times", "10"], cwd=work, env=env)
    from aligner.io.qdr import qdr_dir
    flight = qdr_dir() / "StraightLine" / "path_1"
    if (flight / "GT.csv").is_file():
        _run([str(exe), "qdr", "--flight", str(flight), "--out", "q.json"], cwd=work, env=env)
        assert json.loads((work / "q.json").read_text())
    t_total = time.perf_counter() - t0
    print(f"wheel + venv + install {t_install:.0f} s; with the commands {t_total:.0f} s")

    # the C library was compiled from the wheel's sources into the fresh cache
    assert len(list((tmp_path / "cache").glob(f"lib{CB.RUNTIME_NAME}-*.so"))) == 1
    res = json.loads((d / "r.json").read_text())
    assert res["method"] == "differential" and res["settings"]["backend"] == "c"
    # the same files through the checkout's C backend: the same C code compiled with the
    # same flags, so the same numbers to float rounding (1e-12 relative is loose for that)
    from aligner.cli.main import main
    assert main(["estimate", "--master", str(d / "master.csv"), "--slave", str(d / "slave.csv"), "--method",
                 "differential", "--set", "backend=c", "--out", str(tmp_path / "ref.json")]) == 0
    ref = json.loads((tmp_path / "ref.json").read_text())
    np.testing.assert_allclose(res["bias_acc_mps2"], ref["bias_acc_mps2"], rtol=1e-12)
    np.testing.assert_allclose(res["bias_gyro_radps"], ref["bias_gyro_radps"], rtol=1e-12)
    win = json.loads((d / "w.json").read_text())
    assert win["method"] == "windowed"
    truth = json.loads((d / "truth.json").read_text())
    # windowed against the simulated biases: the reported sigma is the Gauss-Newton
    # covariance; 5 sigma per axis (two-sided normal tail 6e-7 each) catches a broken
    # install's garbage while a correct one essentially never fails
    for key, sig in (("bias_acc_mps2", "sigma_bias_acc_mps2"), ("bias_gyro_radps", "sigma_bias_gyro_radps")):
        err = np.abs(np.subtract(win[key], truth[key]))
        assert np.all(err < 5 * np.asarray(win[sig])), (key, err, win[sig])
    # windowed's compiled step in the same cache as the C library ($ALIGNER_CACHE_DIR), none in $XDG_CACHE_HOME
    assert list((tmp_path / "cache").rglob("windowed_step_*.so")), "windowed's step was not compiled"
    assert not list((tmp_path / "xdg").rglob("*.so")), "a build ignored $ALIGNER_CACHE_DIR"
