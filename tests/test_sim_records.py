"""aligner.sim.simulator's real-record options (time origin, jitter, master rate, drop-outs, gaps),
the generation in chunks (simulate_stream) and the absolute time column
(aligner.io.row_writer), as written by `aligner simulate`."""
from __future__ import annotations

import json

import numpy as np
import pytest

from aligner.cli.main import main
from aligner.io.timestamps import format_times
from aligner.sim.sensors import sample_rates
from aligner.sim.simulator import simulate, simulate_stream

QUIET = dict(vrw_mps_rts=0.0, arw_rad_rts=0.0, bias_acc_mps2=0.0, bias_gyro_radps=0.0)
REAL = dict(time_origin_s=1_700_000_000, slave_jitter_s=3e-4, master_jitter_s=3e-4, master_rate_hz=50.0,
            drop_slave=25, slave_gaps=[[20.0, 1.5]])


def stacked(stream):
    """The chunks of a SimulationStream concatenated."""
    parts = list(stream.chunks())

    def cat(fn):
        return np.concatenate([fn(c) for c in parts])

    return dict(tm=cat(lambda c: c.master.nav.t_s), rpy=cat(lambda c: c.master.nav.rpy_rad),
                lat=cat(lambda c: c.master.nav.lat_rad), h=cat(lambda c: c.master.nav.h_m),
                fm=cat(lambda c: c.master.imu.f_b_mps2), wm=cat(lambda c: c.master.imu.w_ib_b_radps),
                ts=cat(lambda c: c.slave.t_s), fs=cat(lambda c: c.slave.f_b_mps2), ws=cat(lambda c: c.slave.w_ib_b_radps))


def whole(sim):
    m, s = sim.master, sim.slave
    return dict(tm=m.nav.t_s, rpy=m.nav.rpy_rad, lat=m.nav.lat_rad, h=m.nav.h_m, fm=m.imu.f_b_mps2,
                wm=m.imu.w_ib_b_radps, ts=s.t_s, fs=s.f_b_mps2, ws=s.w_ib_b_radps)


def test_jittered_stamps_stay_within_their_bound_and_in_order():
    j = 3e-4
    sim = simulate("S4", seed=1, duration_s=60, slave_jitter_s=j, master_jitter_s=j)
    for t, rate in ((sim.slave.t_s, 100.0), (sim.master.nav.t_s, 100.0)):
        dev = t - np.arange(len(t)) / rate
        assert np.abs(dev).max() < j and t[0] >= 0.0          # first sample never before t = 0
        # 6001 uniform draws: the largest |dev| below 0.95 j has probability 0.95^6000 ~ 1e-134
        assert np.abs(dev).max() > 0.95 * j
        assert abs(dev.mean()) < 5 * j / np.sqrt(3 * len(t))  # zero-mean: 5 sigma of the mean
    # the two streams draw their own jitter
    assert not np.array_equal(sim.slave.t_s, sim.master.nav.t_s)


def test_instant_samples_are_the_motion_at_their_jittered_instant():
    sim = simulate("S4", seed=2, duration_s=20, slave_jitter_s=4e-4, master_jitter_s=2e-4, **QUIET)
    f, w = sim.trajectory.imu(sim.slave.t_s)
    np.testing.assert_array_equal(sim.slave.f_b_mps2, f)        # the same evaluation, bit for bit
    np.testing.assert_array_equal(sim.slave.w_ib_b_radps, w)
    nav = sim.trajectory.nav(sim.master.nav.t_s)
    np.testing.assert_array_equal(sim.master.nav.rpy_rad, nav.rpy_rad)
    np.testing.assert_array_equal(sim.master.nav.lat_rad, nav.lat_rad)


@pytest.mark.parametrize("samples", ["mean-prev", "mean-next"])
def test_interval_means_cover_the_real_jittered_intervals(samples):
    """Sample k is the mean over [t_k-1, t_k] (mean-prev) or [t_k, t_k+1] (mean-next) of
    the jittered stamps. Reference: composite Simpson with 64 panels over the interval
    (error h^4/180 |f''''| with h = 1.6e-4 s: < 1e-15 here) of the continuous IMU;
    tolerance 1e-13 m/s^2 and 1e-15 rad/s, rounding of ~10 m/s^2 and 0.1 rad/s sums."""
    sim = simulate("S4", seed=3, duration_s=10, imu_samples=samples, slave_jitter_s=4e-4, **QUIET)
    t = sim.slave.t_s
    ks = np.arange(1, len(t) - 1, 97)
    for k in ks:
        a, b = (t[k - 1], t[k]) if samples == "mean-prev" else (t[k], t[k + 1])
        x = np.linspace(a, b, 129)
        f, w = sim.trajectory.imu(x)
        wt = np.ones(129)
        wt[1:-1:2], wt[2:-1:2] = 4, 2
        wt /= wt.sum()
        np.testing.assert_allclose(sim.slave.f_b_mps2[k], wt @ f, rtol=0, atol=1e-13)
        np.testing.assert_allclose(sim.slave.w_ib_b_radps[k], wt @ w, rtol=0, atol=1e-15)
    # and the means differ from the unjittered ones by more than that: the intervals moved
    clean = simulate("S4", seed=3, duration_s=10, imu_samples=samples, **QUIET)
    assert np.abs(clean.slave.w_ib_b_radps - sim.slave.w_ib_b_radps).max() > 1e-7


@pytest.mark.slow
def test_white_noise_of_jittered_interval_means_scales_with_the_interval():
    """Mean over h of white noise of density N: std N / sqrt(h). With no motion error
    (slave - master ideal IMU on the same intervals is the noise alone), the noise
    times sqrt(h / step) has the nominal std N sqrt(rate): 15000 samples x 3 axes give
    the std to 0.33 % (1 / sqrt(2 x 45000); held to 1.7 %, 5 sigma). Unscaled, +-4 ms jitter at 100 Hz
    (h in 2..18 ms) would make it ~10 % larger (E[step/h] ~ 1.2)."""
    n_acc = 1e-3
    sim = simulate("S2", seed=4, duration_s=150, imu_samples="mean-prev", slave_jitter_s=4e-3, rate_hz=100,
                   bias_acc_mps2=0.0, bias_gyro_radps=0.0, vrw_mps_rts=n_acc, arw_rad_rts=0.0)
    t = sim.slave.t_s

    def fn(tt):
        f, w = sim.trajectory.imu(tt)
        return np.concatenate([f, w], axis=1)

    h = np.diff(t)
    ideal = sample_rates(fn, t[1:], "mean-prev", h, sim.trajectory.breakpoints_s)
    noise = sim.slave.f_b_mps2[1:] - ideal[:, :3]
    np.testing.assert_allclose((noise * np.sqrt(h / 0.01)[:, None]).std(), n_acc * 10, rtol=0.017)
    assert noise.std() > 1.05 * n_acc * 10      # the scaling is there: short intervals are noisier


@pytest.mark.slow
def test_drop_outs_and_gaps_are_counted_and_placed():
    sim = simulate("S4", seed=5, duration_s=60, drop_slave=25, slave_gaps=[[20.0, 1.5], [40.0, 0.3]],
                   drop_master=4, master_gaps=[[30.0, 0.5]])
    n = 6001
    gap_samples = 149 + 29                   # nominal times strictly inside (20, 21.5) and (40, 40.3)
    p = sim.truth.params
    assert len(sim.slave.t_s) == n - 25 - gap_samples == p["slave_samples"]
    assert len(sim.master.nav.t_s) == n - 4 - 49 == p["master_epochs"]
    k = np.rint(sim.slave.t_s * 100).astype(int)
    missing = np.setdiff1d(np.arange(n), k)
    single = missing[~np.isin(missing - 1, missing) & ~np.isin(missing + 1, missing)]
    assert len(single) == 25 and np.allclose(single / 100, p["slave_dropped_t_s"])
    steps = np.diff(sim.slave.t_s)
    assert np.sum(np.isclose(steps, 0.02)) == 25                 # each drop-out: one double step
    assert np.isclose(steps.max(), 1.5) and np.sum(steps > 0.05) == 2
    assert np.isclose(np.diff(sim.master.nav.t_s).max(), 0.5)
    # the kept samples are those of the clean record, untouched
    clean = simulate("S4", seed=5, duration_s=60)
    np.testing.assert_array_equal(sim.slave.f_b_mps2, clean.slave.f_b_mps2[k])
    # the drops come from the seed
    again = simulate("S4", seed=5, duration_s=60, drop_slave=25, slave_gaps=[[20.0, 1.5], [40.0, 0.3]])
    np.testing.assert_array_equal(again.slave.t_s, sim.slave.t_s)


@pytest.mark.slow
@pytest.mark.parametrize("m_rate", [50.0, 37.3])
def test_master_at_its_own_rate(m_rate):
    sim = simulate("S4", seed=6, duration_s=30, imu_samples="mean-prev", master_rate_hz=m_rate, **QUIET)
    m = sim.master
    n = int(np.floor(30 * m_rate + 1e-9)) + 1
    assert len(m.nav.t_s) == len(m.imu.t_s) == n and len(sim.slave.t_s) == 3001
    np.testing.assert_array_equal(m.nav.t_s, np.arange(n) / m_rate)
    np.testing.assert_array_equal(m.nav.rpy_rad, sim.trajectory.nav(m.nav.t_s).rpy_rad)

    def fn(tt):
        f, w = sim.trajectory.imu(tt)
        return np.concatenate([f, w], axis=1)

    ref = sample_rates(fn, m.imu.t_s, "mean-prev", 1 / m_rate, sim.trajectory.breakpoints_s)
    np.testing.assert_array_equal(m.imu.w_ib_b_radps, ref[:, 3:])       # means over the master's own step
    # the slave is what it is on the 100-Hz grid
    clean = simulate("S4", seed=6, duration_s=30, imu_samples="mean-prev", **QUIET)
    np.testing.assert_array_equal(sim.slave.w_ib_b_radps, clean.slave.w_ib_b_radps)
    assert sim.truth.params["master_rate_hz"] == m_rate


def test_clean_options_given_explicitly_change_nothing():
    a = simulate("S3", seed=7, duration_s=5, grade="consumer")
    b = simulate("S3", seed=7, duration_s=5, grade="consumer", time_origin_s=0, master_rate_hz=100.0,
                 slave_jitter_s=0.0, master_jitter_s=0.0, drop_slave=0, slave_gaps=[])
    for key, val in whole(a).items():
        np.testing.assert_array_equal(val, whole(b)[key])
    assert "record_meaning" not in a.truth.params


def test_time_origin_is_carried_in_memory():
    sim = simulate("S4", seed=8, duration_s=5, time_origin_s=1.7e9)
    assert sim.slave.time_origin_s == sim.master.time_origin_s == sim.master.imu.time_origin_s == 1.7e9
    assert sim.slave.t_s[0] == 0.0 and sim.truth.params["time_origin_s"] == 1.7e9


@pytest.mark.slow
def test_stream_gives_simulates_numbers():
    """Chunks with the ODE in one piece: bit for bit (every stream drawn in order, the
    jitter per seeded block). The ODE in pieces: within a few ulp of the IMU's values
    (the ODE's rtol 1e-13 moves the latitude by ~1e-16 rad)."""
    kw = dict(scenario="S4", grade="consumer", seed=9, duration_s=25, imu_samples="mean-prev",
              gm_sigma_acc_mps2=1e-3, rw_acc_mps2_rts=1e-4, time_offset_s=0.002, drop_master=2, **REAL)
    ref = whole(simulate(**kw))
    got = stacked(simulate_stream(chunk_epochs=777, piece_s=None, **kw))
    for key in ref:
        np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
    kw = dict(scenario="S4", grade="paper", seed=9, duration_s=120, rate_hz=10)
    ref = whole(simulate(**kw))
    got = stacked(simulate_stream(chunk_epochs=300, piece_s=25.0, **kw))
    np.testing.assert_array_equal(got["ts"], ref["ts"])
    np.testing.assert_allclose(got["lat"], ref["lat"], rtol=0, atol=1e-15)     # rad; 1e-15 rad = 6 nm
    np.testing.assert_allclose(got["h"], ref["h"], rtol=0, atol=1e-8)          # m
    np.testing.assert_allclose(got["fs"], ref["fs"], rtol=0, atol=1e-14)       # a few ulp of 10 m/s^2
    np.testing.assert_allclose(got["ws"], ref["ws"], rtol=0, atol=1e-16)


def test_stream_chunks_read_once():
    s = simulate_stream("S2", duration_s=2, seed=1)
    list(s.chunks())
    with pytest.raises(RuntimeError, match="once"):
        list(s.chunks())


def test_format_times_keeps_every_digit():
    origin = 1_700_000_000
    t = np.array([0.0, 1e-5, 0.000123456789, 0.5, 0.99999999999999989, 1.0, 12.0003, 35999.98765432101])
    text = format_times(t, origin)
    assert text[0] == "1700000000.0" and text[1] == "1700000000.00001" and text[3] == "1700000000.5"
    assert text[5] == "1700000001.0" and text[7].startswith("1700035999.98765432")
    for s, x in zip(text, t):
        w, frac = s.split(".")
        assert (int(w) - origin) + float("0." + frac) == x        # bit for bit
    assert format_times([0.25], 0) == ["0.25"]                      # no origin: '%.17g'
    with pytest.raises(ValueError, match="whole"):
        format_times([0.0], 0.5)
    with pytest.raises(ValueError, match=">= 0"):
        format_times([-0.1], origin)


def read_rows(path):
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
        lines = fh.read().splitlines()
    times = [ln.split(",", 1)[0] for ln in lines]
    vals = np.array([[float(x) for x in ln.split(",")[1:]] for ln in lines])
    return header, times, vals


def test_cli_writes_absolute_times_that_read_back_exactly(tmp_path, capsys):
    out = tmp_path / "run"
    sets = []
    for key, val in REAL.items():
        sets += ["--set", f"{key}={json.dumps(val)}"]
    assert main(["simulate", "--scenario", "S4", "--duration-s", "30", "--seed", "10", "--out", str(out)] + sets) == 0
    assert "wrote 2827 slave samples and 1501 master epochs" in capsys.readouterr().out
    ref = simulate("S4", duration_s=30, seed=10, **REAL)
    origin = REAL["time_origin_s"]
    for name, t_ref, v_ref in (
            ("slave.csv", ref.slave.t_s, np.column_stack([ref.slave.f_b_mps2, ref.slave.w_ib_b_radps])),
            ("master.csv", ref.master.nav.t_s, np.column_stack([
                ref.master.nav.rpy_rad, ref.master.nav.v_ned_mps, ref.master.nav.lat_rad, ref.master.nav.lon_rad,
                ref.master.nav.h_m, ref.master.imu.f_b_mps2, ref.master.imu.w_ib_b_radps]))):
        _, times, vals = read_rows(out / name)
        assert all(s.startswith("17000000") for s in times)
        back = np.array([(int(s.split(".")[0]) - origin) + float("0." + s.split(".")[1]) for s in times])
        np.testing.assert_array_equal(back, t_ref)                  # every digit of the stamp kept
        np.testing.assert_array_equal(vals, v_ref)                  # '%.17g' round-trips the rest
    truth = json.loads((out / "truth.json").read_text())
    assert truth["time_origin_s"] == origin and truth["slave_gaps"] == [[20.0, 1.5]]
    assert truth["drop_slave"] == 25 and len(truth["slave_dropped_t_s"]) == 25
    assert truth["master_rate_hz"] == 50.0 and truth["slave_jitter_s"] == 3e-4


@pytest.mark.parametrize("kwargs, match", [
    (dict(slave_jitter_s=0.005), "half a step"),
    (dict(master_jitter_s=-1e-4), "master_jitter_s"),
    (dict(master_rate_hz=20.0, master_jitter_s=0.03), "half a step"),
    (dict(time_origin_s=1.5), "whole number"),
    (dict(time_origin_s=-10), "whole number"),
    (dict(time_origin_s=float("nan")), "time_origin_s"),
    (dict(master_rate_hz=0.5), "master_rate_hz"),
    (dict(drop_slave=-1), "drop_slave"),
    (dict(drop_slave=2.5), "drop_slave"),
    (dict(drop_slave=10_000), "too many"),
    (dict(slave_gaps=[[5.0]]), "pair"),
    (dict(slave_gaps=[[5.0, 0.0]]), "length_s > 0"),
    (dict(slave_gaps=[[9.5, 1.0]]), "within"),
    (dict(slave_gaps=[[2.0, 1.0], [2.5, 1.0]]), "overlap"),
    (dict(master_gaps=5), "list"),
    (dict(wobble_s=1.0), "unknown parameter"),
])
def test_bad_record_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate("S2", duration_s=10, rate_hz=100, seed=0, **kwargs)


def test_row_writer_appends_chunks_and_refuses_a_wrong_width(tmp_path):
    from aligner.io.row_writer import RowWriter

    path = tmp_path / "x.csv"
    t = np.array([0.0, 0.01, 0.5, 1.25])
    v = np.arange(8.0).reshape(4, 2) / 3
    with RowWriter(path, ("t_s", "a", "b"), 1_700_000_000) as w:
        w.write(t[:3], v[:3])
        w.write(t[3:], v[3:])
        w.write(t[:0], v[:0])                         # an empty chunk writes nothing
        with pytest.raises(ValueError, match="value columns"):
            w.write(t, v[:, :1])
    assert w.rows == 4
    header, times, vals = read_rows(path)
    assert header == ["t_s", "a", "b"] and times[-1] == "1700000001.25"
    np.testing.assert_array_equal(vals, v)
