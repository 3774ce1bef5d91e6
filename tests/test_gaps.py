"""aligner.records.gaps (drop-outs bridged, gaps split, one time origin) and the loaders' time:
absolute stamps without loss of precision, gaps no longer refused."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aligner.core import columns as C
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.errors import InputError
from aligner.io import csv_files as io
from aligner.io import csv_writers, timestamps
from aligner.records import gaps as G
from aligner.records import resample
from aligner.sim.simulator import simulate

H = 0.01  # s, the 100 Hz step of the simulated records


def record(samples="mean-prev", duration_s=6.0, seed=3):
    sim = simulate("S4", duration_s=duration_s, rate_hz=1 / H, seed=seed, imu_samples=samples, grade="consumer")
    return sim.master, sim.slave


def nav_subset(nav: NavSolution, keep) -> NavSolution:
    return NavSolution(nav.t_s[keep], nav.rpy_rad[keep], nav.v_ned_mps[keep], nav.lat_rad[keep],
                       nav.lon_rad[keep], nav.h_m[keep])


def master_subset(m: MasterData, keep) -> MasterData:
    return dataclasses.replace(m, nav=nav_subset(m.nav, keep), imu=None if m.imu is None else m.imu.subset(keep))


def drop(n: int, *index_sets) -> np.ndarray:
    keep = np.ones(n, bool)
    for ix in index_sets:
        keep[ix] = False
    return keep


# --- a clean record ------------------------------------------------------------------
def test_clean_record_is_returned_as_it_is():
    m, s = record()
    c = G.condition(m, s, 0.1)
    assert len(c.segments) == 1 and c.segments[0][0] is m and c.segments[0][1] is s
    assert c.gaps == [] and c.samples_bridged == 0


def test_jitter_of_ten_percent_is_sampling_not_drop_out():
    m, s = record("instant")
    rng = np.random.default_rng(0)
    # stamps moved by up to +-10 % of the step: steps vary by up to +-20 %, below 1.5 steps
    t = s.t_s + rng.uniform(-0.1, 0.1, len(s)) * H
    sj = dataclasses.replace(s, t_s=t)
    c = G.condition(m, sj, 0.1)
    assert c.gaps == [] and c.samples_bridged == 0 and c.segments[0][1] is sj


# --- drop-outs -------------------------------------------------------------------------
def test_instant_drop_outs_keep_the_longer_step():
    m, s = record("instant")
    keep = drop(len(s), [100], [300, 301, 302])
    c = G.condition(m, s.subset(keep), 0.1)
    assert [(g.stream, g.missing, g.action) for g in c.gaps] == [("slave", 1, "bridged"), ("slave", 3, "bridged")]
    assert c.gaps[0].start_s == s.t_s[99] and c.gaps[0].length_s == s.t_s[101] - s.t_s[99]
    assert c.samples_bridged == 4
    (ms, ss), = c.segments
    assert len(ss) == keep.sum() and ss.bridged is None       # nothing invented
    np.testing.assert_array_equal(ss.t_s, s.t_s[keep])
    assert ms is m


@pytest.mark.parametrize("samples", ["mean-prev", "mean-next"])
def test_mean_drop_outs_are_put_back_interpolated_and_flagged(samples):
    m, s = record(samples)
    lost = [100, 300, 301, 302]
    keep = drop(len(s), lost)
    c = G.condition(m, s.subset(keep), 0.1)
    assert c.samples_bridged == 4 and "interval means put back" in c.bridging
    (_, ss), = c.segments
    assert len(ss) == len(s) and ss.bridged.sum() == 4
    np.testing.assert_array_equal(np.flatnonzero(ss.bridged), lost)
    # evenly spaced epochs: on this uniform grid the very epochs lost (to rounding)
    np.testing.assert_allclose(ss.t_s, s.t_s, rtol=0, atol=1e-14)
    # measured samples untouched, bit for bit
    np.testing.assert_array_equal(ss.f_b_mps2[~ss.bridged], s.f_b_mps2[keep])
    # the bridged values are the linear interpolation of the neighbours: w = 1/2 and 1/4, 2/4, 3/4
    np.testing.assert_allclose(ss.f_b_mps2[100], 0.5 * (s.f_b_mps2[99] + s.f_b_mps2[101]), rtol=1e-15)
    for j, k in enumerate([300, 301, 302], start=1):
        w = j / 4
        np.testing.assert_allclose(ss.w_ib_b_radps[k], (1 - w) * s.w_ib_b_radps[299] + w * s.w_ib_b_radps[303],
                                   rtol=1e-14, atol=1e-18)


def test_master_drop_outs_nav_as_is_imu_means_put_back():
    m, s = record("mean-prev")
    keep = drop(len(m.nav.t_s), [200, 201])
    mm = master_subset(m, keep)
    c = G.condition(mm, s, 0.1)
    assert [(g.stream, g.missing, g.action) for g in c.gaps] == [("master", 2, "bridged")]
    (ms, ss), = c.segments
    assert ss is s
    assert len(ms.nav.t_s) == keep.sum()                      # nav: the longer step as it is
    assert len(ms.imu.t_s) == len(m.imu.t_s) and ms.imu.bridged.sum() == 2


def test_bridged_variance_factor_monte_carlo():
    """Pure white noise (sigma = 1): drop single samples (and runs of 2) and compare the
    bridged values with the samples dropped."""
    rng = np.random.default_rng(7)
    n = 60_001
    t = np.arange(n) * H
    x = rng.standard_normal((n, 6))
    slave = ImuData(t, x[:, :3], x[:, 3:], "mean-prev")
    nav = NavSolution(t, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n))
    master = MasterData(nav=nav)
    single = np.arange(5, n - 5, 10)                           # isolated drop-outs
    c = G.condition(master, slave.subset(drop(n, single)), 0.1)
    (_, ss), = c.segments
    assert c.samples_bridged == single.size
    err = np.hstack([ss.f_b_mps2, ss.w_ib_b_radps])[ss.bridged] - x[single]
    ratio = err.var() / 1.0
    # 6 x 6000 errors: the variance's relative standard error is sqrt(2 / 36000) = 0.75 %; 4 sigma
    assert ratio == pytest.approx(G.BRIDGED_VARIANCE_FACTOR, rel=4 * np.sqrt(2 / err.size))
    # runs of two: w = 1/3 and 2/3, factor 1 + 4/9 + 1/9 = 14/9 each
    pairs = np.concatenate([np.arange(5, n - 5, 10), np.arange(6, n - 5, 10)])
    c = G.condition(master, slave.subset(drop(n, pairs)), 0.1)
    (_, ss), = c.segments
    err = np.hstack([ss.f_b_mps2, ss.w_ib_b_radps])[ss.bridged] - x[np.sort(pairs)]
    assert float(G.bridged_variance_factor(1 / 3)) == pytest.approx(14 / 9, rel=1e-15)
    assert err.var() == pytest.approx(14 / 9, rel=4 * np.sqrt(2 / err.size))
    # the sum over a drop-out of 2 and its two neighbours, against the motion (zero here):
    # variance (m + 2)^2 / 2 = 8, i.e. 2 + m (m + 4) / 2 with the integrated factor
    xs = np.hstack([ss.f_b_mps2, ss.w_ib_b_radps])
    k = np.flatnonzero(ss.bridged)[0::2]                      # the first of each pair
    sums = xs[k - 1] + xs[k] + xs[k + 1] + xs[k + 2]
    assert sums.var() == pytest.approx(2 + 2 * float(G.integrated_variance_factor(2)), rel=4 * np.sqrt(2 / sums.size))


# --- gaps ------------------------------------------------------------------------------
def test_slave_gap_splits_into_segments():
    m, s = record("instant")
    keep = drop(len(s), slice(250, 300))                      # 0.51 s step > max_gap_s 0.1 s
    sg = s.subset(keep)
    c = G.condition(m, sg, 0.1)
    assert [(g.stream, g.start_s, g.missing, g.action) for g in c.gaps] == [("slave", s.t_s[249], 50, "split")]
    assert c.samples_bridged == 0
    (m1, s1), (m2, s2) = c.segments
    np.testing.assert_array_equal(s1.t_s, s.t_s[:250])
    np.testing.assert_array_equal(s2.t_s, s.t_s[300:])
    np.testing.assert_array_equal(s2.f_b_mps2, s.f_b_mps2[300:])
    # one clock: the master's own rows at the slave's epochs (no resampling needed)
    np.testing.assert_array_equal(m1.nav.t_s, s1.t_s)
    np.testing.assert_array_equal(m2.nav.rpy_rad, m.nav.rpy_rad[300:])
    np.testing.assert_array_equal(m2.imu.f_b_mps2, m.imu.f_b_mps2[300:])
    # a master at 50 Hz: the slave's span plus SUPPORT_STEPS samples where it has them
    # (none before 0)
    half = np.arange(0, len(m.nav.t_s), 2)
    m50 = master_subset(m, half)
    (m1, s1), (m2, s2) = G.condition(m50, sg, 0.1).segments
    k = G.SUPPORT_STEPS
    # segment 1 ends at 2.49 s: the 50 Hz epochs up to 2.50 s (index 125), then k more
    np.testing.assert_array_equal(m1.nav.t_s, m.nav.t_s[half][:125 + 1 + k])
    np.testing.assert_array_equal(m2.nav.t_s, m.nav.t_s[half[half >= 300 - 2 * k]])
    np.testing.assert_array_equal(m2.imu.f_b_mps2, m.imu.f_b_mps2[half[half >= 300 - 2 * k]])
    np.testing.assert_array_equal(s2.t_s, s.t_s[300:])


def test_gap_threshold_is_max_gap_s_or_two_and_a_half_steps():
    m, s = record("instant")
    # a step of 3 h: a gap with max_gap_s = 0.02, a drop-out with the default 0.1
    sg = s.subset(drop(len(s), [100, 101]))
    assert [g.action for g in G.condition(m, sg, 0.02).gaps] == ["split"]
    assert [g.action for g in G.condition(m, sg, 0.1).gaps] == ["bridged"]
    # a step of 2 h is a drop-out however small max_gap_s (threshold >= 2.5 h)
    assert [g.action for g in G.condition(m, s.subset(drop(len(s), [100])), 1e-4).gaps] == ["bridged"]


def test_master_gap_removes_the_slave_inside_it():
    m, s = record("instant")
    mg = master_subset(m, drop(len(m.nav.t_s), slice(200, 240)))
    c = G.condition(mg, s, 0.1)
    assert [(g.stream, g.action) for g in c.gaps] == [("master", "split")]
    (m1, s1), (m2, s2) = c.segments
    assert s1.t_s[-1] == m.nav.t_s[199] and s2.t_s[0] == m.nav.t_s[240]
    assert m1.nav.t_s[-1] == m.nav.t_s[199] and m2.nav.t_s[0] == m.nav.t_s[240]  # nothing across the gap
    assert len(s1) + len(s2) == len(s) - 40


def test_short_stretch_between_gaps_is_dropped_and_listed():
    m, s = record("instant")
    # 5 samples (300..304) between two gaps
    sg = s.subset(drop(len(s), slice(250, 300), slice(305, 350)))
    c = G.condition(m, sg, 0.1)
    assert len(c.segments) == 2
    dropped = [g for g in c.gaps if g.action == "dropped"]
    assert len(dropped) == 1 and dropped[0].missing == 5 and dropped[0].start_s == s.t_s[300]
    assert dropped[0].to_dict() == {"stream": "slave", "start_s": s.t_s[300], "length_s": s.t_s[304] - s.t_s[300],
                                    "missing": 5, "action": "dropped"}
    with pytest.raises(InputError, match="no stretch of at least 8 slave samples") as exc:
        G.condition(m, s.subset(np.r_[0:5, 100:105]), 0.1)
    # the spans and the counts that make it so, in the message
    assert "the slave's 10 samples cover t = " in str(exc.value) and "the longest stretch between gaps holds 5" \
        in str(exc.value), str(exc.value)


def test_non_increasing_time_is_refused():
    m, s = record("instant")
    t = s.t_s.copy()
    t[10] = t[9]
    with pytest.raises(InputError) as e:
        G.condition(m, dataclasses.replace(s, t_s=t), 0.1)
    assert e.value.column == C.TIME and e.value.row == 11


# --- time origin -------------------------------------------------------------------------
def test_time_origins_are_aligned():
    m, s = record("instant")
    origin = 1_700_000_000.0
    s_abs = dataclasses.replace(s, time_origin_s=origin)
    # the master counted from 10 s earlier: its t_s are 10 s larger
    nav = dataclasses.replace(m.nav, t_s=m.nav.t_s + 10.0)
    m_abs = MasterData(nav=nav, imu=dataclasses.replace(m.imu, t_s=m.imu.t_s + 10.0, time_origin_s=origin - 10),
                       source=m.source, time_origin_s=origin - 10)
    c = G.condition(m_abs, s_abs, 0.1)
    (ms, ss), = c.segments
    assert ss is s_abs and ms.time_origin_s == origin and ms.imu.time_origin_s == origin
    # (t + 10) - 10: two roundings at the spacing of numbers below 16 s, 1.8e-15 s
    np.testing.assert_allclose(ms.nav.t_s, s.t_s, rtol=0, atol=4e-15)
    np.testing.assert_allclose(ms.imu.t_s, s.t_s, rtol=0, atol=4e-15)


# --- absolute time in the CSV files ----------------------------------------------------------
T_ABS = 1_700_000_000  # s, a Unix time


def write_rows(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows))
    return path


def test_absolute_stamps_keep_their_microseconds(tmp_path):
    n = 40
    stamps = [f"{T_ABS}.{123456 + 10_000 * k:06d}" if 123456 + 10_000 * k < 10**6 else
              f"{T_ABS + 1}.{123456 + 10_000 * k - 10**6:06d}" for k in range(n)]
    p = write_rows(tmp_path / "abs.csv", C.IMU, [[s, "0", "0", "-9.8", "0", "0", "0"] for s in stamps])
    imu = io.load_imu(p)
    assert imu.time_origin_s == T_ABS
    exact = 0.123456 + 0.01 * np.arange(n)
    # the relative times are rounded once at their own float64 spacing (< 1e-16 s below 1 s);
    # a float parse of 1700000000.123456 would be off by up to 1.2e-7 s
    np.testing.assert_allclose(imu.t_s, exact, rtol=0, atol=1e-15)
    assert np.max(np.abs(np.array([float(s) for s in stamps]) - T_ABS - exact)) > 1e-9


@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_absolute_time_round_trip(tmp_path, samples):
    m, s = record(samples, duration_s=3.0)
    rng = np.random.default_rng(1)
    t = s.t_s + 0.3 + rng.uniform(-0.05, 0.05, len(s)) * H     # jittered, not on a decimal grid
    s_abs = dataclasses.replace(s, t_s=t, time_origin_s=float(T_ABS))
    csv_writers.write_imu_csv(tmp_path / "s.csv", s_abs)
    first = (tmp_path / "s.csv").read_text().split("\n")[1].split(",")[0]
    assert first.startswith(f"{T_ABS}.3")
    back = io.load_imu(tmp_path / "s.csv", samples)
    assert back.time_origin_s == T_ABS
    # 20 decimals of the fraction, then one rounding of the sum (spacing 4.4e-16 at 3 s): far
    # inside the 1e-9 s asked of absolute time
    np.testing.assert_allclose(back.t_s, t, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(back.f_b_mps2, s.f_b_mps2)
    m_abs = MasterData(nav=dataclasses.replace(m.nav, t_s=m.nav.t_s + 5.25), source=m.source,
                       time_origin_s=float(T_ABS - 5))
    csv_writers.write_master_csv(tmp_path / "m.csv", m_abs)
    mb = io.load_master(tmp_path / "m.csv")
    assert mb.time_origin_s == T_ABS
    # the origin moved to the first stamp's whole second: t_s shifted by 5 s exactly
    np.testing.assert_allclose(mb.nav.t_s, m.nav.t_s + 0.25, rtol=0, atol=1e-14)
    # and condition() brings both to one origin
    c = G.condition(mb, back, 0.1)
    assert c.segments[0][0].time_origin_s == T_ABS


def test_split_seconds_exact_forms():
    w, f = timestamps.split_seconds(["1700000000.000001", "-1.25", "+3", ".5", "1.7000000001234567e9", " 12.5 "])
    assert w.tolist() == [1700000000, -2, 3, 0, 1700000000, 12]
    np.testing.assert_allclose(f, [1e-6, 0.75, 0.0, 0.5, 0.1234567, 0.5], rtol=0, atol=1e-16)
    # the fast path: plain decimals, whole numbers among them
    w, f = timestamps.split_seconds(["1700000000.25", "1700000001", "1700000001.000000000000000001"])
    assert w.tolist() == [1700000000, 1700000001, 1700000001] and f.tolist() == [0.25, 0.0, 1e-18]


def test_small_times_read_as_before(tmp_path):
    """A record counted from 0 (or any time below ABSOLUTE_TIME_S): origin 0, the float parse."""
    stamps = ["0", "0.01", "0.02", "0.030000000000000002", "5.3"]
    p = write_rows(tmp_path / "rel.csv", C.IMU, [[s, "0", "0", "-9.8", "0", "0", "0"] for s in stamps])
    imu = io.load_imu(p)
    assert imu.time_origin_s == 0.0
    np.testing.assert_array_equal(imu.t_s, [float(s) for s in stamps])


def test_loaders_accept_gaps_refuse_time_going_back(tmp_path):
    rows = [[f"{T_ABS}.{k:02d}", "0", "0", "-9.8", "0", "0", "0"] for k in range(0, 100, 1)]
    del rows[20:60]                                            # a 0.41 s gap: no error now
    p = write_rows(tmp_path / "gap.csv", C.IMU, rows)
    assert len(io.load_imu(p)) == 60
    rows[30][0] = rows[29][0]                                  # a repeated stamp on line 32
    p = write_rows(tmp_path / "dup.csv", C.IMU, rows)
    with pytest.raises(InputError) as e:
        io.load_imu(p)
    assert (e.value.path, e.value.column, e.value.line) == (str(p), C.TIME, 32)
    assert ("dup.csv: column 't_s', line 32: time 1700000000.690000000 s is not after "
            "1700000000.690000000 s at line 31") in str(e.value)
    rows[30][0] = f"{T_ABS}.50"                                # going back
    with pytest.raises(InputError, match="line 32: time .* must increase strictly"):
        io.load_imu(write_rows(tmp_path / "back.csv", C.IMU, rows))


def test_column_map_time_keeps_decimals_of_large_counts(tmp_path):
    """ms since 1970 with decimals (1700000000123.456 ms): the origin is the zero's whole
    second, t_s the rest, exact to the float64 spacing of t_s (not of 1.7e12)."""
    from aligner.io.column_map import read_pair

    m, s = record("instant", duration_s=2.0)
    t_ms = [f"{T_ABS * 1000 + 123 + 10 * k}.456" for k in range(len(s))]
    nav = m.nav
    rows_m = [[t, *(f"{v:.17g}" for v in (*nav.rpy_rad[k], *nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k],
                                          nav.h_m[k]))] for k, t in enumerate(t_ms)]
    rows_s = [[t, *(f"{v:.17g}" for v in (*s.f_b_mps2[k], *s.w_ib_b_radps[k]))] for k, t in enumerate(t_ms)]
    write_rows(tmp_path / "m.csv", ["ms", "r", "p", "y", "n", "e", "d", "la", "lo", "h"], rows_m)
    write_rows(tmp_path / "s.csv", ["ms", "ax", "ay", "az", "gx", "gy", "gz"], rows_s)
    (tmp_path / "map.toml").write_text(
        '[slave]\ntime = { column = "ms", unit = "ms", origin = "epoch" }\n'
        'accel = { columns = { x = "ax", y = "ay", z = "az" } }\ngyro = { columns = { x = "gx", y = "gy", z = "gz" } }\n'
        '[master]\ntime = { column = "ms", unit = "ms", origin = "epoch" }\n'
        'attitude = { columns = { roll = "r", pitch = "p", yaw = "y" } }\n'
        'velocity = { columns = { north = "n", east = "e", down = "d" } }\n'
        'position = { columns = { lat = "la", lon = "lo", h = "h" } }\n')
    mm, ss = read_pair(tmp_path / "m.csv", tmp_path / "s.csv", tmp_path / "map.toml")
    assert mm.time_origin_s == ss.time_origin_s == T_ABS
    # the zero (the first stamp) is 0.123456 s past the whole second; the rest are whole ms
    # steps: (k * 10) * 1e-3 + 0.123456, a few float64 roundings near 2 s (4.4e-16 each)
    np.testing.assert_allclose(ss.t_s, 0.123456 + 0.01 * np.arange(len(s)), rtol=0, atol=2e-15)
    np.testing.assert_array_equal(mm.nav.t_s, ss.t_s)


# --- resampling a master at another rate, both grids jittered -------------------------------
def _gauss_means(traj, t, samples):
    """Exact interval means of the trajectory's (f, w) over each sample's real interval
    (aligner.core.samples.cell_edges' convention), 8-point Gauss-Legendre (exact to degree 15)."""
    from numpy.polynomial.legendre import leggauss

    from aligner.core.samples import cell_edges

    xg, wg = leggauss(8)
    e = cell_edges(t, samples)
    a, b = e[:-1], e[1:]
    f, w = traj.imu((0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * xg[None, :]).ravel())
    return 0.5 * np.einsum("nqd,q->nd", np.hstack([f, w]).reshape(len(t), 8, 6), wg)


def _resampling_errors(traj, rate_hz, samples, jitter, seed=0):
    """Max errors (attitude rad, velocity m/s, lat rad, master IMU accel m/s^2, gyro rad/s)
    of common_epochs: a master at rate_hz (jittered +-10 % or not) to a jittered 100 Hz slave."""
    from scipy.spatial.transform import Rotation

    from aligner.records.epochs import common_epochs

    def grid(rate, dur, jit, sd):
        n = int(dur * rate)
        return 0.5 + (np.arange(n) + (np.random.default_rng(sd).uniform(-0.05, 0.05, n) if jit else 0)) / rate

    tm, ts = grid(rate_hz, 18.5, jitter, seed), grid(100.0, 18.0, True, 99) + 0.2
    x = np.hstack(traj.imu(tm)) if samples == "instant" else _gauss_means(traj, tm, samples)
    master = MasterData(nav=traj.nav(tm), imu=ImuData(tm, x[:, :3], x[:, 3:], samples))
    zeros = np.zeros((len(ts), 3))
    mr, sr = common_epochs(master, ImuData(ts, zeros, zeros, samples))
    t = sr.t_s
    assert t[0] >= tm[0] and t[-1] <= tm[-1] and len(t) > 0.9 * len(ts)
    truth = traj.nav(t)
    rot = Rotation.from_euler("ZYX", mr.nav.rpy_rad[:, ::-1]) * Rotation.from_euler("ZYX", truth.rpy_rad[:, ::-1]).inv()
    xt = np.hstack(traj.imu(t)) if samples == "instant" else _gauss_means(traj, t, samples)
    e = np.abs(np.hstack([mr.imu.f_b_mps2, mr.imu.w_ib_b_radps]) - xt)
    return np.array([rot.magnitude().max(), np.abs(mr.nav.v_ned_mps - truth.v_ned_mps).max(),
                     np.abs(mr.nav.lat_rad - truth.lat_rad).max(), e[:, :3].max(), e[:, 3:].max()])


@pytest.mark.parametrize("samples", ["instant", "mean-prev", "mean-next"])
def test_resampling_a_jittered_master_at_another_rate(samples):
    """S4 S-turn; master at 37.3 Hz (no integer ratio to the slave's 100 Hz) or 18.65 Hz,
    both grids jittered +-10 %. Splines on the real epochs: the errors keep their order
    (attitude, velocity and instant samples O(h^4), interval means O(h^3) through the
    running integral) and stay within twice-and-a-half the uniform grid's (measured 1.9x:
    the longest step is 1.1 h, 1.1^4 = 1.46, and the spline's constant grows on uneven
    knots)."""
    traj = simulate("S4", duration_s=20.0, rate_hz=100.0, seed=1).trajectory
    jit = _resampling_errors(traj, 37.3, samples, True)
    uni = _resampling_errors(traj, 37.3, samples, False)
    coarse = _resampling_errors(traj, 18.65, samples, True)
    keep = [0, 1, 3, 4]
    assert np.all(jit[keep] <= 2.5 * uni[keep]), (jit, uni)
    # latitude: at 37.3 Hz already at float64 rounding (4e-16 rad); times the Earth's radius
    # the position error is below 0.1 um even at 18.65 Hz
    assert jit[2] * 6.4e6 < 1e-7 and coarse[2] * 6.4e6 < 1e-7
    # halving the rate: x16 for O(h^4), x8 for O(h^3); at least half of that
    order = np.array([4, 4, 0, 4, 4]) if samples == "instant" else np.array([4, 4, 0, 3, 3])
    ratio = coarse / jit
    assert np.all(ratio[keep] >= 0.5 * 2.0 ** order[keep]), ratio
    # and in absolute terms: far below what the estimators resolve (a 1e-6 rad/s gyro
    # bias makes 1e-6 rad in one second; 1e-4 m/s^2 accelerometer bias)
    assert jit[0] < 1e-9 and jit[1] < 1e-8 and jit[3] < 1e-6 and jit[4] < 1e-7


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), None, "0.1", True])
def test_max_gap_s_must_be_a_positive_number(bad):
    m, s = record("instant", duration_s=1.0)
    with pytest.raises(ValueError, match="max_gap_s must be a positive number"):
        G.condition(m, s, bad)


def test_records_on_different_time_scales_are_named():
    """A master in GPS seconds and a slave in Unix seconds (315964800 s apart) do not
    overlap; the message says which origins were used."""
    m, s = record("instant", duration_s=2.0)
    mg = dataclasses.replace(m, time_origin_s=1_384_000_000.0)
    with pytest.raises(InputError, match=r"do not overlap.*time origin 1700000000 s; the master's own is 1384000000 s"):
        G.condition(mg, dataclasses.replace(s, time_origin_s=float(T_ABS)), 0.1)


def test_slerp_on_a_jittered_master_keeps_its_bound():
    """Slerp between jittered 37.3 Hz master epochs, at jittered 100 Hz slave epochs: the
    error of linear interpolation, h^2/8 max|dw/dt| for the longest master step h (the
    10 % allowance of tests/test_io.py for the O(h |w|) terms and the Earth and transport
    rates left out of dw/dt)."""
    from scipy.spatial.transform import Rotation

    sim = simulate("S4", duration_s=20.0, rate_hz=100.0, seed=1)
    traj = sim.trajectory
    rng = np.random.default_rng(5)
    n = int(18.5 * 37.3)
    tm = 0.5 + (np.arange(n) + rng.uniform(-0.05, 0.05, n)) / 37.3
    ts = 0.7 + (np.arange(1800) + rng.uniform(-0.05, 0.05, 1800)) / 100.0
    r = resample.resample_master(MasterData(nav=traj.nav(tm)), ts, attitude="slerp")
    truth = traj.nav(ts)
    err = (Rotation.from_euler("ZYX", r.nav.rpy_rad[:, ::-1])
           * Rotation.from_euler("ZYX", truth.rpy_rad[:, ::-1]).inv()).magnitude()
    t_fine = np.linspace(tm[0], tm[-1], 20001)
    wdot = np.linalg.norm(np.gradient(traj.imu(t_fine)[1], t_fine, axis=0), axis=1).max()
    bound = np.diff(tm).max() ** 2 / 8 * wdot
    assert err.max() <= 1.1 * bound
    assert err.max() >= 0.5 * bound   # the bound is the real size (measured 0.95 of it), not a loose cap
