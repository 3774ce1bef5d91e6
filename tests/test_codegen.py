"""The generated code, checked three ways: against its symbolic source at random points,
compiled C against generated Python, and regeneration byte for byte."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy as sp
from gen_harness import ROOT, c_function, compile_c, draw_inputs, family, family_names, generated_python

N_POINTS = 200
FAMILIES = family_names()


def _functions():
    """(family, function) of every generated function, read from the generated Python
    modules' top-level definitions, so that collecting the tests derives nothing (each
    family's sympy derivation takes seconds; every pytest-xdist worker collects);
    test_generated_modules_define_exactly_the_familys_functions checks the two lists agree."""
    import ast

    out = []
    for f in FAMILIES:
        tree = ast.parse((ROOT / "generated" / "python" / f"{f}.py").read_text())
        out += [(f, n.name) for n in tree.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")]
    return out


def _fn(fam, name):
    return next(fn for fn in family(fam).functions if fn.name == name)


def _scale(ref):
    """What "relative" is relative to: each output entry's own value, floored by that
    entry's RMS over the test points. A residual or an error-rate entry can be a small
    difference of terms a thousand times larger (e.g. dv' minus C f of 30 m/s^2) at some
    point; its double evaluation then carries the rounding of those terms, which no code
    can avoid, and a per-point relative error would measure the cancellation, not the code."""
    rms = np.sqrt(np.mean(ref**2, axis=0, keepdims=True))
    return np.maximum(np.maximum(np.abs(ref), rms), 1e-300)


def _py_outputs(fam, fn, values):
    out = getattr(generated_python(fam), fn.name)(*values)
    out = out if isinstance(out, tuple) else (out,)
    return np.concatenate([o.reshape(len(values[0]), -1) for o in out], axis=1)


@pytest.mark.slow
@pytest.mark.parametrize("fam,name", _functions())
def test_generated_python_equals_sympy_source(fam, name):
    """Generated numpy vs the symbolic expressions evaluated at 30 digits (mpmath), at 200
    random points. Tolerance 1e-12 relative to the size of each output's entries: double
    evaluation of these expressions loses a few hundred ulp at most (products and sums of
    a few dozen terms), well under 1e-12 (see _scale for what the error is relative to)."""
    fn = _fn(fam, name)
    rng = np.random.default_rng(sum(map(ord, name)))
    values = draw_inputs(fn, N_POINTS, rng)
    symbols = [s for a in fn.inputs for s in a.flat()]
    ref_fn = sp.lambdify(symbols, fn.output_exprs(), modules="mpmath", cse=True)
    got = _py_outputs(fam, fn, values)
    mpmath.mp.dps = 30
    ref = np.empty_like(got)
    for k in range(N_POINTS):
        flat = [mpmath.mpf(float(x)) for v in values for x in np.ravel(v[k])]
        ref[k] = [float(x) for x in ref_fn(*flat)]
    scale = _scale(ref)
    rel = np.abs(got - ref) / scale
    assert np.all(np.isfinite(got))
    assert rel.max() < 1e-12, f"{fam}.{name}: worst relative error {rel.max():.2e}"


@pytest.mark.slow
def test_generated_modules_define_exactly_the_familys_functions():
    """The collected list (_functions, from the generated files) is every function of
    every symbolic family, in order, and nothing else."""
    assert _functions() == [(f, fn.name) for f in FAMILIES for fn in family(f).functions]


@pytest.fixture(scope="module")
def clib(tmp_path_factory):
    return compile_c(tmp_path_factory.mktemp("cgen"))


@pytest.mark.parametrize("fam,name", _functions())
def test_generated_c_equals_generated_python(clib, fam, name):
    """C compiled with -std=c99 -Wall -Wextra -Werror -pedantic, called through ctypes, vs
    the generated numpy at 200 random points, 1e-13 relative: the two evaluate the same
    CSE sequence in double; they may differ only by libm vs numpy's sin/cos/atan2 (1 ulp)
    propagated through a few dozen operations."""
    fn = _fn(fam, name)
    rng = np.random.default_rng(sum(map(ord, name)) + 1)
    values = draw_inputs(fn, N_POINTS, rng)
    py = _py_outputs(fam, fn, values)
    call = c_function(clib, fn)
    c = np.array([np.concatenate([o.ravel() for o in call(*[v[k] for v in values])])
                  for k in range(N_POINTS)])
    scale = _scale(py)
    rel = np.abs(c - py) / scale
    assert rel.max() < 1e-13, f"{fam}.{name}: worst C vs Python relative difference {rel.max():.2e}"


@pytest.mark.slow
def test_regeneration_is_byte_identical(tmp_path):
    """`python -m derive --out TMP` reproduces generated/ exactly (no file added, missing
    or changed). To accept a change on purpose: `make derive` and commit."""
    env = dict(os.environ, PYTHONHASHSEED="0")
    proc = subprocess.run([sys.executable, "-m", "derive", "--out", str(tmp_path)], cwd=ROOT,
                          env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    committed = {p.relative_to(ROOT / "generated") for p in (ROOT / "generated").rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts}
    fresh = {p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()}
    assert committed == fresh, f"files differ: only committed {committed - fresh}, only fresh {fresh - committed}"
    import difflib
    for rel in sorted(fresh):
        a = (ROOT / "generated" / rel).read_text()
        b = (tmp_path / rel).read_text()
        if a != b:
            diff = "".join(list(difflib.unified_diff(a.splitlines(True), b.splitlines(True),
                                                     f"generated/{rel}", f"fresh/{rel}"))[:60])
            pytest.fail(f"generated/{rel} is stale; run `make derive`:\n{diff}")


def test_c_symbols_prefixed_and_no_allocation(clib):
    """Every exported symbol starts with aligner_; no malloc/free in the sources."""
    so = next(Path(p) for p in [clib._name])
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True).stdout
    funcs = [l.split()[-1] for l in out.splitlines() if " T " in l]
    assert funcs and all(f.startswith("aligner_") for f in funcs), funcs
    for src in (ROOT / "generated" / "c").glob("*.[ch]"):
        text = src.read_text()
        assert "malloc" not in text and "free(" not in text, src
        assert text.startswith("/*\n * Generated by derive."), src


def test_banner_names_the_builder_of_each_output():
    """derive_family attributes each output to the derive function that returned it (or,
    for a matrix assembled from returned entries, their builder), located by inspect, and
    leaves the derive modules as it found them."""
    import inspect

    import derive.earth as E
    from derive.codegen import derive_family, emit_family

    before = dict(vars(E))
    fam = derive_family(E.earth)
    assert dict(vars(E)) == before                      # every wrapper removed again
    b = fam.builders
    assert [x.function for x in b[("earth_radii", "radii_m")]] == ["radii"]        # Matrix([rn, re]) of radii()
    assert [x.function for x in b[("normal_gravity", "g_mps2")]] == ["gravity"]
    assert [x.function for x in b[("mechanization_rates", "v_dot_mps2")]] == ["velocity_rate"]
    g = b[("normal_gravity", "g_mps2")][0]
    assert (g.module, g.line) == ("derive.earth", inspect.getsourcelines(E.gravity)[1])
    assert g.section == "2" and b[("mechanization_rates", "dcm_dot")][0].section == "3"
    assert (fam.derivation.module, fam.derivation.function) == ("derive.earth", "earth")
    banner = emit_family(fam)["c/aligner_earth.c"].split("*/")[0]
    assert f"normal_gravity g_mps2: derive.earth:gravity:{g.line} (docs/formulation.md section 2)" in banner
