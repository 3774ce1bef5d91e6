"""Fuzz the input paths with file mutations (tests/fuzz_mutations.py): every damaged
master/slave pair is refused by the Python loaders, by `aligner estimate` (exit 2) and
by aligner_stream (exit 2), each naming the file and the same line; every harmless
reformatting gives the clean result bit for bit, in all three.

CI runs FUZZ_EXAMPLES examples (about 4 s, C build included); benchmarks/inputs_fuzz.py runs
thousands.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from fuzz_mutations import mutations
from hypothesis import HealthCheck, given, settings
from stream_helpers import build, c_location, python_verdict, stream

from aligner.cli.main import main
from aligner.core.data import MasterData
from aligner.io import csv_files as io
from aligner.io import csv_writers
from aligner.sim.simulator import simulate

FUZZ_EXAMPLES = int(os.environ.get("ALIGNER_FUZZ_EXAMPLES", "40"))


@pytest.fixture(scope="module")
def clean(tmp_path_factory, aligner_stream_exe):
    return make_clean(tmp_path_factory.mktemp, aligner_stream_exe)


def make_clean(mktemp, exe=None):
    """A clean pair (S1, 4 s at 100 Hz; the master without its IMU columns, which
    aligner_stream does not read) and its results from each interface; mktemp(name)
    gives a new folder; exe: a built aligner_stream (None: built here)."""
    d = mktemp("clean")
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=4, seed=1)
    m, s = d / "master.csv", d / "slave.csv"
    csv_writers.write_master_csv(m, MasterData(nav=sim.master.nav))
    csv_writers.write_imu_csv(s, sim.slave)
    exe = exe if exe is not None else build(mktemp("cbuild"))
    ref = Clean({"files": {"master": m.read_bytes(), "slave": s.read_bytes()},
                 "loaded": (io.load_master(m), io.load_imu(s)), "exe": exe,
                 "cli": _cli(m, s, d / "r.json")[1]})
    if exe is not None:
        proc = stream(exe, m, s)
        assert proc.returncode == 0, proc.stderr
        ref["stream"] = proc.stdout
    return ref


class Clean(dict):
    """The clean pair and its results (a short repr for hypothesis' failure reports)."""

    def __repr__(self) -> str:
        return "<clean S1 pair>"


def _cli(m, s, out):
    import contextlib
    import io as sio

    err = sio.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(sio.StringIO()):
        rc = main(["estimate", "--master", str(m), "--slave", str(s), "--method", "differential",
                   "--out", str(out), "--force"])
    if rc != 0:
        return rc, err.getvalue()
    res = json.loads(out.read_text())
    res.pop("provenance", None)          # the run's time and the files' names differ by design
    return rc, res


def _same_data(a, b) -> bool:
    (ma, sa), (mb, sb) = a, b
    na, nb = ma.nav, mb.nav
    return all(np.array_equal(x, y) for x, y in (
        (na.t_s, nb.t_s), (na.rpy_rad, nb.rpy_rad), (na.v_ned_mps, nb.v_ned_mps), (na.lat_rad, nb.lat_rad),
        (na.lon_rad, nb.lon_rad), (na.h_m, nb.h_m), (sa.t_s, sb.t_s), (sa.f_b_mps2, sb.f_b_mps2),
        (sa.w_ib_b_radps, sb.w_ib_b_radps)))


def check_mutation(mutation, clean, d):
    """The contract of the module docstring for one mutation, files written under d."""
    files, names, lines = mutation.apply(clean["files"])
    paths = {w: d / f"{w}.csv" for w in ("master", "slave")}
    for w, p in paths.items():
        p.write_bytes(files[w])
    allowed = {str(paths[w]) for w in names}
    py = python_verdict(paths["master"], paths["slave"])
    rc, cli = _cli(paths["master"], paths["slave"], d / "r.json")
    c = stream(clean["exe"], paths["master"], paths["slave"]) if clean["exe"] is not None else None
    if mutation.benign:
        assert py is None, (mutation.kind, py)
        loaded = (io.load_master(paths["master"]), io.load_imu(paths["slave"]))
        assert _same_data(loaded, clean["loaded"]), mutation.kind
        assert rc == 0 and cli == clean["cli"], (mutation.kind, cli)
        if c is not None:
            assert c.returncode == 0 and c.stdout == clean["stream"], (mutation.kind, c.stderr)
        return
    assert py is not None, mutation.kind
    assert py.path in allowed and py.line is not None, (mutation.kind, str(py))
    if lines is not None:
        assert py.line in lines, (mutation.kind, str(py), lines)
    assert rc == 2 and py.path in cli and f"line {py.line}" in cli, (mutation.kind, cli)
    assert "Traceback" not in cli
    if c is not None:
        assert c.returncode == 2, (mutation.kind, c.returncode, c.stderr)
        loc = c_location(c.stderr)
        assert loc is not None and loc[0] in allowed, (mutation.kind, c.stderr)
        if lines is None:
            assert loc[1] == py.line, (mutation.kind, c.stderr, str(py))
        else:
            assert loc[1] in lines, (mutation.kind, c.stderr, lines)


@settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@pytest.mark.slow  # over a second: the fast tier stays under two minutes
@given(mutation=mutations())
def test_mutated_files_are_refused_with_a_location_or_read_as_the_clean_ones(mutation, clean, tmp_path):
    check_mutation(mutation, clean, tmp_path)
