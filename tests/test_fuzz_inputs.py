"""Fuzz the input paths with file mutations (tests/fuzz_mutations.py): every damaged
master/slave pair is refused by the Python loaders, by `aligner estimate` (exit 2) and
by aligner_stream (exit 2), each naming the file and the same line; every harmless
reformatting gives the clean result bit for bit, in all three. Every damaged column map
is refused naming the map file and the key; a reformatted one reads as the clean one.
Random bad samples pushed to the online API (non-finite, far or repeated stamps, values
no sensor or navigation solution gives) are each refused with InputError and change
nothing: the estimate after the good samples equals, bit for bit, that of the feed
without them, on both backends.

CI runs FUZZ_EXAMPLES file examples (about 4 s, C build included; marked slow),
MAP_EXAMPLES map examples and ONLINE_EXAMPLES online examples per backend (fast tier);
benchmarks/inputs_fuzz.py runs thousands of file examples.
"""
from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from fuzz_mutations import CLEAN_MAP, map_mutations, mutations
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stream_helpers import build, c_location, python_verdict, stream

from aligner import online
from aligner.cli.main import main
from aligner.core.data import MasterData
from aligner.core.errors import InputError
from aligner.core.settings import KalmanSettings
from aligner.io import csv_files as io
from aligner.io import csv_writers
from aligner.io.column_map import load_map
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


# --- column maps ------------------------------------------------------------------------------------
MAP_EXAMPLES = int(os.environ.get("ALIGNER_FUZZ_MAP_EXAMPLES", "60"))   # about 0.1 s: no C, no estimate


@settings(max_examples=MAP_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=map_mutations())
def test_mutated_column_maps_are_refused_naming_the_file_and_key_or_read_as_the_clean_one(mutation, tmp_path):
    kind, benign, text = mutation
    p = tmp_path / "map.toml"
    p.write_text(text)
    if benign:
        assert load_map(p) == CLEAN_MAP, kind
        return
    with pytest.raises(InputError) as exc:
        load_map(p)
    assert str(exc.value).startswith(f"{p}: key '"), (kind, text, str(exc.value))


# --- the online API ---------------------------------------------------------------------------------
ONLINE_EXAMPLES = int(os.environ.get("ALIGNER_FUZZ_ONLINE_EXAMPLES", "8"))
ONLINE_KF = {"grade": "consumer", "passes": 1, **KalmanSettings.MEASUREMENT_NOISE_FALLBACK}
ONLINE_EPOCHS = 120
_STAMPS = (math.inf, -math.inf, math.nan, 1e9, -1e9, 1e300, "repeat")
#: a value no sample may hold, per stream and argument (index into push_master's or
#: push_slave's arguments; None: the argument is a scalar)
_BAD = {
    "master": [(0, None, _STAMPS), (1, (0, 1, 2), (math.nan, math.inf, 100.0, -1e9)),
               (2, (0, 1, 2), (math.nan, math.inf, 1e300, -2e4)), (3, None, (math.nan, math.pi / 2, 10.0)),
               (4, None, (math.nan, math.inf, 1e3)), (5, None, (math.nan, 1e300, -1e7))],
    "slave": [(0, None, _STAMPS), (1, (0, 1, 2), (math.nan, math.inf, 1e6, -1e7)),
              (2, (0, 1, 2), (math.nan, 1e300, -1e3))],
}


@st.composite
def bad_samples(draw):
    """{epoch: [(stream, argument, component or None, value), ...]}: corrupt copies pushed
    before that epoch's good samples."""
    out: dict = {}
    for _ in range(draw(st.integers(1, 6))):
        stream = draw(st.sampled_from(("master", "slave")))
        arg, comps, values = draw(st.sampled_from(_BAD[stream]))
        comp = None if comps is None else draw(st.sampled_from(comps))
        out.setdefault(draw(st.integers(1, ONLINE_EPOCHS - 1)), []).append((stream, arg, comp, draw(st.sampled_from(values))))
    return out


def _online_feed(sim, backend, bad) -> tuple:
    """Feed sim's first ONLINE_EPOCHS epochs to online.Kalman, each bad sample pushed (and
    refused with InputError naming its stream and field) before its epoch's good ones;
    the final estimate and sigma arrays and the refusal count."""
    nav, sl = sim.master.nav, sim.slave
    est = online.Kalman(ONLINE_KF, rate_hz=100.0, backend=backend)
    for k in range(ONLINE_EPOCHS):
        good = {"master": [nav.t_s[k], np.array(nav.rpy_rad[k]), np.array(nav.v_ned_mps[k]), nav.lat_rad[k],
                           nav.lon_rad[k], nav.h_m[k]],
                "slave": [sl.t_s[k], np.array(sl.f_b_mps2[k]), np.array(sl.w_ib_b_radps[k])]}
        for which, arg, comp, value in bad.get(k, []):
            args = [a.copy() if isinstance(a, np.ndarray) else a for a in good[which]]
            if value == "repeat":        # the stream's previous stamp again
                value = (nav.t_s if which == "master" else sl.t_s)[k - 1]
            if comp is None:
                args[arg] = value
            else:
                args[arg][comp] = value
            with pytest.raises(InputError, match=f"{which} stream: field '"):
                (est.push_master if which == "master" else est.push_slave)(*args)
        est.push_master(*good["master"])
        est.push_slave(*good["slave"])
    e = est.finish()
    return (e.epoch, e.t_s, e.bias_acc_mps2, e.bias_gyro_radps, e.sigma_bias_acc_mps2, e.sigma_bias_gyro_radps,
            sum(est.refused.values()))


@pytest.fixture(scope="module")
def online_clean():
    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=ONLINE_EPOCHS / 100.0 + 0.1, seed=7)
    return sim, {b: _online_feed(sim, b, {}) for b in ("c", "python")}


@pytest.mark.parametrize("backend", ["c", "python"])
@settings(max_examples=ONLINE_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bad=bad_samples())
def test_random_bad_online_samples_are_refused_and_change_nothing(online_clean, backend, bad):
    sim, clean = online_clean
    got = _online_feed(sim, backend, bad)
    assert got[-1] == sum(len(v) for v in bad.values())          # each refused, counted once
    for a, b in zip(got[:-1], clean[backend][:-1]):
        np.testing.assert_array_equal(a, b)                      # bit for bit: the feed without them
