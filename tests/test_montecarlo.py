"""Monte Carlo harness (aligner.evaluation.montecarlo, benchmarks/mc_campaign.py): the figures of
merit on hand-made inputs, and the same numbers through the process pool and Dask."""
from __future__ import annotations

import importlib
import importlib.util
import io
import math
from pathlib import Path

import numpy as np
import pytest

E = importlib.import_module("aligner.estimators.estimate")  # the module (aligner.estimate is also the function)
from aligner.evaluation import montecarlo as M  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------ T10
def test_t10_on_a_synthetic_series_with_known_settling_times():
    t = np.round(np.arange(0.0, 10.0 + 1e-9, 0.1), 10)
    truth = np.array([1.0, -2.0, 0.5, 4.0, 1.0])
    est = np.empty((len(t), 5))
    est[:, 0] = 1.0 + 0.5 * np.exp(-t)       # |e| <= 0.1 from t = ln 5 = 1.609: first sample 1.7
    est[:, 1] = -2.0 + 0.1                   # always inside (|e| = 0.1 |b| exactly: inclusive)
    est[:, 2] = 0.5 + 0.06                   # never inside: 0.06 > 0.05
    est[:, 3] = 4.0                          # inside, except one excursion at t = 5.0
    est[50, 3] = 4.5
    est[:, 4] = 1.0
    est[-1, 4] = np.nan                      # NaN at the end: not settled
    got = M.t10(t, est, truth)
    assert got[0] == pytest.approx(1.7)
    assert got[1] == 0.0
    assert got[2] == math.inf
    assert got[3] == pytest.approx(5.1)
    assert got[4] == math.inf


def test_t10_counts_from_the_record_start_not_the_first_estimate():
    # an estimator that reports from 1 s on, already inside the band: T10 = 1 s, not 0
    t = np.array([1.0, 2.0, 3.0])
    est = np.array([[1.01], [1.0], [0.99]])
    assert M.t10(t, est, [1.0])[0] == 1.0
    assert np.isnan(M.t10(np.array([]), np.zeros((0, 1)), [1.0])[0])


def test_value_at_takes_the_latest_estimate_available():
    t = np.array([0.0, 0.5, 1.0, 1.5])
    v = np.arange(8.0).reshape(4, 2)
    assert list(M.value_at(t, v, 1.0)) == [4.0, 5.0]
    assert list(M.value_at(t, v, 1.2)) == [4.0, 5.0]
    assert np.all(np.isnan(M.value_at(t + 2.0, v, 1.0)))      # series starts later
    assert np.all(np.isnan(M.value_at(t, v, 3.0)))            # beyond the end by > one step


# ----------------------------------------------------------------------- NEES
def test_nees_on_hand_made_errors():
    q, dof = M.nees([1.0, -2.0, 0.5, 3.0, np.nan, 1.0], [1.0, 1.0, 0.25, 3.0, 1.0, 0.0])
    # 1 + 4 + 4 + 1; the NaN error and the zero sigma are left out
    assert q == pytest.approx(10.0)
    assert dof == 4


def test_nees_band_matches_simulated_chi_square_means():
    rng = np.random.default_rng(7)
    n_runs, n_trials = 20, 40000
    means = rng.chisquare(6, size=(n_trials, n_runs)).mean(axis=1)
    lo, hi = M.nees_band(6 * n_runs, n_runs)
    # the band's coverage by Monte Carlo: binomial std sqrt(.95 .05 / 40000) = 0.0011;
    # 0.005 is > 4 of those
    inside = np.mean((means >= lo) & (means <= hi))
    assert inside == pytest.approx(0.95, abs=0.005)
    assert np.mean(means < lo) == pytest.approx(0.025, abs=0.003)


@pytest.mark.slow
def test_nees_of_consistent_gaussian_errors_falls_in_the_band():
    rng = np.random.default_rng(3)
    sigma = np.array([1e-5, 2e-5, 3e-5, 1e-8, 5e-9, 2e-8])
    hits, trials, n = 0, 2000, 50
    for _ in range(trials):
        q = [M.nees(rng.standard_normal(6) * sigma, sigma)[0] for _ in range(n)]
        lo, hi = M.nees_band(6 * n, n)
        hits += lo <= np.mean(q) <= hi
    # 95 % nominal; binomial std over 2000 trials 0.005, tolerance 3 of them
    assert hits / trials == pytest.approx(0.95, abs=0.015)
    # sigmas reported twice too small: NEES ~ 24, far outside
    q = [M.nees(rng.standard_normal(6) * sigma, sigma / 2)[0] for _ in range(n)]
    assert np.mean(q) > M.nees_band(6 * n, n)[1]


# ----------------------------------------------------------------- summarise
def _fake_run(case, seed, err, t10_val, nees_val=6.0):
    rec = dict(case=case.name, ok=True, error="", nees=nees_val, nees_dof=6,
               wall_sim_s=0.1, wall_estimate_s=0.2)
    for j, ax in enumerate(M.AXES):
        rec[f"truth_{ax}"] = -1e-3 if j < 3 else 1e-6
        rec[f"t10_{ax}"] = t10_val
        for t in M.CURVE_TIMES_S:
            rec[f"err_{t:g}s_{ax}"] = err
    return rec


def test_summarise_order_statistics_and_rms_over_bound():
    case = M.Case("S2", 0.0, "paper", "fake", duration_s=60.0)
    errs = [1.0, -1.0, 2.0, -2.0]            # RMS = sqrt(2.5)
    t10s = [1.0, 2.0, 3.0, math.inf]
    runs = [_fake_run(case, s, e, t) for s, (e, t) in enumerate(zip(errs, t10s))]
    times = list(M.CURVE_TIMES_S)
    bound = dict(times_s=times, simple=[[2.0] * 6 for _ in times], fisher=None, fisher_error="x",
                 density=[1e-5] * 3 + [1e-8] * 3)
    camp = M.Campaign(runs=runs, bounds={case.sim_key: bound}, cases=[case], seeds={"fake": [0, 1, 2, 3]}, wall_s=1)
    row = M.summarise(camp)[0]
    assert row["n_runs"] == 4 and row["n_failed"] == 0
    assert row["t10_median_acc_x"] == 2.0            # lower middle order statistic
    assert row["t10_p95_gyro_z"] == math.inf         # the never-settled run, not interpolated
    assert row["rms_3s_acc_y"] == pytest.approx(math.sqrt(2.5))
    assert row["eff_60s_gyro_x"] == pytest.approx(math.sqrt(2.5) / 2.0)
    assert row["bound_source"] == "simple"
    assert row["nees_mean"] == 6.0 and row["nees_in_band"]
    assert row["wall_run_median_s"] == pytest.approx(0.3)
    # bound-limited T10 (N / (0.1 |b|))^2: (1e-5 / 1e-4)^2 = 0.01 s, (1e-8 / 1e-7)^2 = 0.01 s
    assert row["t10_bound_median_acc_z"] == pytest.approx(0.01)
    assert row["t10_bound_median_gyro_y"] == pytest.approx(0.01)


# ------------------------------------------------------------ methods, failures
def test_discovery_skips_a_method_that_does_not_import_and_failures_are_kept(monkeypatch):
    def broken(master, slave, **settings):
        raise RuntimeError("estimator exploded")

    monkeypatch.setitem(E.METHODS, "mc_test_missing", "aligner.no_such_module:fn")
    monkeypatch.setitem(E.METHODS, "mc_test_broken", broken)
    names = M.available_methods()
    assert "mc_test_missing" not in names
    assert "mc_test_broken" in names and "differential" in names
    rec = M.run_one(M.Case("S2", 0.0, "paper", "mc_test_broken", duration_s=1.0), 0)
    assert not rec["ok"] and "estimator exploded" in rec["error"]
    assert math.isnan(rec["est_acc_x"]) and math.isnan(rec["t10_gyro_z"]) and rec["nees_dof"] == 0
    assert rec["truth_acc_x"] == 0.001                 # the paper grade's b_a x


def test_method_settings_per_grade_and_grade_passthrough(monkeypatch):
    assert M.method_settings("differential", "consumer") == {"feedback_interval_s": 1.0}
    assert M.method_settings("differential", "paper") == {}

    import dataclasses

    from aligner.core import settings as S

    @dataclasses.dataclass(frozen=True)
    class TakesGrade(S.Settings):
        grade: str = S.setting("paper", "the sensor grade", check=S.grade_name)

    # one registry entry: the function and its settings class (aligner.estimators.registry)
    monkeypatch.setitem(E.METHODS, "mc_test_grade", E.Method(lambda master, slave, **kw: None, TakesGrade))
    assert M.method_settings("mc_test_grade", "tactical") == {"grade": "tactical"}
    monkeypatch.setitem(E.METHODS, "mc_test_no_grade", lambda master, slave, **kw: None)
    assert M.method_settings("mc_test_no_grade", "tactical") == {}


def test_a_real_run_on_a_short_record_has_sensible_figures():
    rec = M.run_one(M.Case("S1", 90.0, "paper", "differential", duration_s=3.0), 1)
    assert rec["ok"], rec["error"]
    # the differential's expanding-window mean has no lag: T10 <= 0.2 s on the paper
    # grade (tests/test_differential.py derives the probability of a later crossing)
    for ax in M.AXES:
        assert 0.0 <= rec[f"t10_{ax}"] <= 0.2
    assert math.isnan(rec["err_10s_acc_x"])            # beyond the record
    assert rec["nees_dof"] == 6 and rec["nees"] > 0


# ---------------------------------------------------------- pool == Dask
def _strip(results):
    out = []
    for r in results:
        group = r if isinstance(r, list) else [r]
        out.append([{k: v for k, v in g.items() if not k.startswith("wall_")} for g in group])
    return out


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.slow
def test_process_pool_and_dask_local_cluster_give_identical_numbers():
    distributed = pytest.importorskip("distributed")
    # differential only: its numbers are a deterministic function of the record
    cases = [M.Case("S1", 45.0, "paper", "differential", duration_s=3.0),
             M.Case("S4", 0.0, "consumer", "differential", duration_s=3.0)]
    keys = list(dict.fromkeys(c.sim_key for c in cases))
    tasks = [("bound", k) for k in keys] + [("runs", c.sim_key, s, (c.method,)) for s in (0, 1) for c in cases]
    pool = M.execute(tasks, workers=2, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        dask = M.execute(tasks, scheduler=client, progress=False)
    assert all(r is not None for r in pool) and all(r is not None for r in dask)
    assert _same(_strip(pool), _strip(dask))
    runs = [g for r in pool[len(keys):] for g in r]
    assert all(r["ok"] for r in runs), [r["error"] for r in runs]
    assert len({r["seed"] for r in runs}) == 2 and len({r["case"] for r in runs}) == 2
    # different seeds are different records: the numbers are not a constant
    assert runs[0]["est_acc_x"] != runs[2]["est_acc_x"]


# ------------------------------------------------------------------- README
def _script():
    from benchmarks import mc_campaign

    return mc_campaign


def test_readme_section_is_replaced_between_the_markers_only(tmp_path):
    S = _script()
    readme = tmp_path / "README.md"
    readme.write_text(f"# Benchmarks\n\nintro\n\n{S.BEGIN}\nold table\n{S.END}\n\n## Someone else's section\nkeep\n")
    S.write_readme(readme, f"{S.BEGIN}\nnew table\n{S.END}\n")
    text = readme.read_text()
    assert "new table" in text and "old table" not in text
    assert text.startswith("# Benchmarks\n\nintro\n") and text.rstrip().endswith("keep")
    fresh = tmp_path / "none.md"
    S.write_readme(fresh, f"{S.BEGIN}\nx\n{S.END}\n")
    assert fresh.read_text().count(S.BEGIN) == 1


def test_simulator_seed_is_per_case_and_reproducible():
    """Per-case seeds: a fixed function of (case, seed) -- the same on every call and
    machine (SeedSequence of the seed and the case key's CRC-32) -- different across cases
    and seeds; "shared" is the seed itself (the campaigns written before); every run
    records the seed it simulated with."""
    a = M.Case("S1", 0.0, "paper", "differential").sim_key
    b = M.Case("S2", 0.0, "paper", "differential").sim_key
    c = M.Case("S1", 0.0, "tactical", "differential").sim_key
    seeds = {M.sim_seed(k, s) for k in (a, b, c) for s in range(50)}
    assert len(seeds) == 150                       # 32-bit words: a collision has probability ~3e-6
    assert M.sim_seed(a, 7) == M.sim_seed(a, 7) == int(np.random.SeedSequence(
        [7, __import__("zlib").crc32(b"S1@000/paper/60s/100Hz")]).generate_state(1, dtype=np.uint32)[0])
    assert M.sim_seed(a, 7, "shared") == 7 == M.sim_seed(b, 7, "shared")
    with pytest.raises(ValueError, match="seed_mode"):
        M.sim_seed(a, 1, "nope")
    rec = M.run_one(M.Case("S2", 0.0, "paper", "differential", duration_s=2.0), 3)
    assert rec["sim_seed"] == M.sim_seed(M.Case("S2", 0.0, "paper", "differential", duration_s=2.0).sim_key, 3)
    old = M.run_one(M.Case("S2", 0.0, "paper", "differential", duration_s=2.0), 3, seed_mode="shared")
    assert old["sim_seed"] == 3 and old["truth_acc_x"] == rec["truth_acc_x"]    # the paper grade's fixed bias
    assert old["est_acc_x"] != rec["est_acc_x"]                                 # other noise
    assert np.isfinite(rec["consistency_statistic"]) and rec["consistency_lo"] < 1 < rec["consistency_hi"]


@pytest.mark.slow
def test_a_journal_keeps_finished_runs_and_a_resumed_campaign_runs_only_the_rest(tmp_path):
    cases = [M.Case("S1", 0.0, "paper", "differential", duration_s=3.0),
             M.Case("S2", 0.0, "tactical", "differential", duration_s=3.0)]
    journal = tmp_path / "journal.jsonl"
    full = M.run_campaign(cases, [0, 1], workers=1, progress=False, journal=journal)
    lines = journal.read_text().splitlines()
    assert len(lines) == 2 + 4                     # two bounds, then (2 records x 2 seeds) run groups
    # a campaign stopped after three tasks, its last line cut in the middle of writing
    journal.write_text("\n".join(lines[:3]) + "\n" + lines[3][:40])
    messages = io.StringIO()
    resumed = M.run_campaign(cases, [0, 1], workers=1, progress=False, journal=journal, stream=messages)
    assert "3 of 6 tasks read back" in messages.getvalue()
    assert len(journal.read_text().splitlines()) == 3 + 1 + 3    # the cut line stays, unread; 3 appended
    # every figure (run numbers, bounds) the same whether computed now or read back; the
    # journal writes floats with repr, exact
    assert _same(_strip(sorted(full.runs, key=lambda r: (r["case"], r["seed"]))),
                 _strip(sorted(resumed.runs, key=lambda r: (r["case"], r["seed"]))))
    assert _same(list(full.bounds.values()), list(resumed.bounds.values()))
