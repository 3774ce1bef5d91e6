"""Figures (aligner.results.plots): the error band is never clipped, the estimate panels are zoomed
so that the final error shows, --plot works for every method, one unit per quantity on
every axis, legends named by the settings used, and the record's own time on every figure
(read back from the matplotlib Figures, not from pixels)."""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from aligner.cli.main import main
from aligner.core import columns as C
from aligner.results import plots


def test_zoom_limits_show_the_final_error_not_the_start():
    # a first-order convergence from 0 to a truth of 1, ending 2e-3 above it, with sigma 1e-3
    t = np.linspace(0.0, 60.0, 6001)
    y = 1.0 + 2e-3 - (1.0 + 2e-3) * np.exp(-t / 0.75)
    sig = np.full_like(t, 1e-3)
    lo, hi = plots.zoom_limits(t, y, sig, truth=1.0)
    assert lo < 1.0 < y[-1] + sig[-1] < hi       # truth, final estimate and its band inside
    assert not lo <= 0.0 <= hi                    # the start (0) is outside: zoomed
    # at least 4 final errors around the truth, and no more than the second half needs (+5 % pad)
    assert hi - lo >= 8 * 2e-3
    assert hi - lo <= 1.1 * 2 * 4 * 2e-3


@pytest.mark.slow  # over a second: matplotlib lays out six log-log panels' ticks
def test_error_band_log_axes_clip_nothing():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 60.0, 601)
    truth = np.r_[1e-3, 2e-3, 3e-3, 1e-6, 5e-6, 8e-6]
    sigma = np.outer(1.0 / np.sqrt(t + 0.1), 0.05 * truth)
    err = sigma * rng.standard_normal(sigma.shape) * 3      # some errors beyond the band
    err[0] = -truth                                         # the estimate starts at zero
    fig = plots.error_band_figure(t, truth + err, sigma, truth, density=0.01 * truth)
    for k, ax in enumerate(fig.axes[:6]):
        fac, unit = plots.ACC_SCALE if k < 3 else plots.GYRO_SCALE
        lo, hi = ax.get_ylim()
        e, s = np.abs(err[:, k]) * fac, sigma[:, k] * fac
        assert e.max() <= hi and 3 * s.max() <= hi, k          # nothing clipped at the top
        assert lo <= s.min(), k                                  # the whole band shows
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        assert ax.get_ylabel() == f"|error|, {unit}"
        # the title gives the final |error| in sigmas, as printed to 2 decimals
        assert f"{e[-1] / s[-1]:.2f}" in ax.get_title()
    # one legend for the figure, below the panels (outside every axes), 1 and 3 sigma named
    assert len(fig.legends) == 1
    texts = [x.get_text() for x in fig.legends[0].get_texts()]
    assert {"1$\\sigma$ reported", "3$\\sigma$ reported", "|estimate - truth|"} <= set(texts)
    plots.pyplot().close(fig)


def test_estimate_label_follows_the_settings():
    from aligner.core.settings import DifferentialSettings, KalmanSettings, WindowedSettings

    # the differential method's default averaging is named as such, never as a low-pass filter
    default = DifferentialSettings().to_dict()
    label = plots.estimate_label("differential", default)
    assert ("low-pass" in label) == (default["filter"] == "lowpass")
    assert ("low-pass" in plots.raw_label("differential", default)) == (default["filter"] == "lowpass")
    mean = plots.estimate_label("differential", DifferentialSettings(filter="mean").to_dict())
    assert "mean" in mean and "low-pass" not in mean
    lp = plots.estimate_label("differential", DifferentialSettings(filter="lowpass", lowpass_tau_s=1.5,
                                                                   lowpass_growth=0.0).to_dict())
    assert "low-pass" in lp and "1.5 s" in lp
    assert "0.3 t" in plots.estimate_label("differential", DifferentialSettings(filter="lowpass",
                                                                               lowpass_growth=0.3).to_dict())
    assert "sliding" in plots.estimate_label("windowed", WindowedSettings(window="sliding", window_s=4.0).to_dict())
    assert "growing" in plots.estimate_label("windowed", WindowedSettings().to_dict())
    assert "feedforward" in plots.estimate_label("kalman", KalmanSettings(mode="feedforward").to_dict())


def _nav(t):
    from aligner.core.data import NavSolution

    z = np.zeros((len(t), 3))
    return NavSolution(t_s=t, rpy_rad=z, v_ned_mps=z, lat_rad=z[:, 0], lon_rad=z[:, 0], h_m=z[:, 0])


def test_record_time_axis_is_the_records_own_time_with_the_stretch_marked():
    from aligner.core.data import ImuData, MasterData

    t = np.arange(100.0, 130.0, 0.01)
    slave = ImuData(t, np.zeros((len(t), 3)), np.zeros((len(t), 3)), "instant")
    ta = plots.record_time_axis(np.linspace(110.0, 120.0, 11), slave)
    assert ta.origin_s == 0.0 and ta.label == plots.TIME_LABEL
    assert ta.span_s == (t[0], t[-1]) and ta.used_s == (110.0, 120.0) and ta.stretch_shown()
    # with a master: where its navigation overlaps the slave (a series' first row comes later)
    nav = dataclasses.replace(_nav(np.arange(95.0, 125.0, 0.1)))
    ta = plots.record_time_axis(np.linspace(100.5, 120.0, 11), slave, master=MasterData(nav=nav))
    assert ta.used_s == (100.0, nav.t_s[-1])
    # the whole record used: nothing shaded
    assert not plots.record_time_axis(t, slave).stretch_shown()
    # absolute stamps (kept relative to a whole-second origin): the label names the origin
    ta = plots.record_time_axis(t, ImuData(t, slave.f_b_mps2, slave.w_ib_b_radps, "instant",
                                           time_origin_s=1_700_000_000.0))
    assert ta.label == "record time - 1700000000 s, s"


def test_truth_density_reads_a_truth_json_dict():
    d = {C.RESULT_BIAS_ACC: [1, 2, 3], C.RESULT_BIAS_GYRO: [4, 5, 6], "vrw_mps_rts": 1e-5, "arw_rad_rts": [1e-8] * 3}
    np.testing.assert_array_equal(plots.truth_density(d), np.r_[[1e-5] * 3, [1e-8] * 3])
    assert plots.truth_density({C.RESULT_BIAS_ACC: [1, 2, 3], C.RESULT_BIAS_GYRO: [4, 5, 6]}) is None


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    assert main(["simulate", "--scenario", "S1", "--heading-deg", "45", "--duration-s", "10", "--seed", "2",
                 "--out", str(d), "--quiet"]) == 0
    return d


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
@pytest.mark.parametrize("method", ["differential", "windowed", "imu", "kalman"])
def test_plot_works_for_every_method(record, tmp_path, method):
    figs = tmp_path / "figs"
    rc = main(["estimate", "--master", str(record / "master.csv"), "--slave", str(record / "slave.csv"),
               "--method", method, "--out", str(tmp_path / "r.json"), "--plot", str(figs),
               "--truth", str(record / "truth.json")])
    assert rc == 0
    names = {p.name for p in figs.iterdir()}
    assert {"imu.png", "bias_acc.png", "bias_gyro.png", "bias_error_band.png"} <= names
    for p in figs.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "r.json").read_text())[C.RESULT_METHOD] == method
    assert math.isfinite(json.loads((tmp_path / "r.json").read_text())[C.RESULT_BIAS_ACC][0])


# --- the figures of every method, read back from their matplotlib Figures --------------------
#: every unit an axis may carry; all others (rad/s, urad/s, ...) are refused
UNITS = {plots.ACC_SCALE[1], plots.GYRO_SCALE[1], plots.RATE_SCALE[1], plots.FORCE_SCALE[1],
         plots.EPS_SCALE[1], "m/s"}
#: the figures with a time axis (all of write_figures')
TIME_FIGURES = ("imu.png", "misalignment.png", "misalignment_rate.png", "bias_acc.png", "bias_gyro.png",
                "velocity_error.png", "optional_unknowns.png")


def legend_texts(fig) -> list[str]:
    return [t.get_text() for lg in fig.legends for t in lg.get_texts()]


def check_units(figs: dict) -> None:
    """Every y label ends in one of UNITS; the biases, rates and misalignment rate in theirs."""
    for name, fig in figs.items():
        for ax in fig.axes:
            lab = ax.get_ylabel()
            assert lab.rsplit(", ", 1)[-1] in UNITS, (name, lab)
            assert "rad/s" not in lab, (name, lab)
    want = {"bias_acc.png": plots.ACC_SCALE[1], "bias_gyro.png": plots.GYRO_SCALE[1],
            "misalignment_rate.png": plots.GYRO_SCALE[1]}
    for name, unit in want.items():
        if name in figs:
            assert all(ax.get_ylabel().endswith(", " + unit) for ax in figs[name].axes), name
    imu_rates = [ax.get_ylabel() for ax in figs["imu.png"].axes if ax.get_ylabel().startswith("w")]
    assert len(imu_rates) == 3 and all(lab.endswith(", deg/s") for lab in imu_rates)
    if "bias_error_band.png" in figs:
        band = [ax.get_ylabel() for ax in figs["bias_error_band.png"].axes]
        assert band == [f"|error|, {plots.ACC_SCALE[1]}"] * 3 + [f"|error|, {plots.GYRO_SCALE[1]}"] * 3


def close_all(figs: dict) -> None:
    for fig in figs.values():
        plots.pyplot().close(fig)


@pytest.fixture(scope="module")
def short_sim():
    from aligner.sim import simulator as sim

    return sim.simulate("S1", 45.0, "paper", duration_s=6.0, seed=2)


@pytest.mark.slow  # over a second per method: an estimate and six figures laid out
@pytest.mark.parametrize("method, settings", [
    ("differential", {}), ("differential", {"filter": "lowpass", "lowpass_growth": 0.0}),
    ("differential", {"backend": "c"}), ("windowed", {}), ("windowed", {"window": "sliding", "window_s": 3.0}),
    ("imu", {}), ("kalman", {})])
def test_figures_of_every_method_carry_the_units_and_the_settings(short_sim, method, settings):
    from aligner import estimate

    res = estimate(short_sim.master, short_sim.slave, method=method, **settings)
    figs = plots.record_figures(res, short_sim.master, short_sim.slave, short_sim.truth)
    try:
        assert {"imu.png", "bias_acc.png", "bias_gyro.png", "bias_error_band.png"} <= set(figs)
        check_units(figs)
        # the legend names the series as the settings made it
        label = plots.estimate_label(method, res.settings)
        for name in ("bias_acc.png", "bias_gyro.png"):
            texts = legend_texts(figs[name])
            assert label in texts, (name, texts)
            if method == "differential":    # both backends: the per-epoch estimates, named by what takes them
                assert plots.raw_label(method, res.settings) in texts
                assert any("low-pass" in t for t in texts) == (res.settings["filter"] == "lowpass"), texts
        assert label in figs["bias_error_band.png"].texts[0].get_text()      # the suptitle
        if method == "differential":
            assert "misalignment.png" in figs
        # a record used whole: its own time (from 0), nothing shaded
        for name in set(TIME_FIGURES) & set(figs):
            for ax in figs[name].axes:
                assert ax.get_xlabel() in ("", plots.TIME_LABEL), (name, ax.get_xlabel())
                marks = [p.get_gid() for p in ax.patches] + [ln.get_gid() for ln in ax.lines]
                assert plots.STRETCH_LABEL not in marks and plots.OUTSIDE_LABEL not in marks, name
    finally:
        close_all(figs)


def shifted(sim, dt_s: float, master_span_s: tuple[float, float]):
    """sim's master and slave with dt_s added to every time, the master's navigation cut to
    master_span_s (s, shifted time): a record whose reference covers a stretch only."""
    from aligner.core.data import MasterData

    nav = sim.master.nav
    t = nav.t_s + dt_s
    keep = (t >= master_span_s[0]) & (t <= master_span_s[1])
    cut = dataclasses.replace(nav, t_s=t[keep], rpy_rad=nav.rpy_rad[keep], v_ned_mps=nav.v_ned_mps[keep],
                              lat_rad=nav.lat_rad[keep], lon_rad=nav.lon_rad[keep], h_m=nav.h_m[keep])
    slave = dataclasses.replace(sim.slave, t_s=sim.slave.t_s + dt_s)
    return MasterData(nav=cut), slave


def check_record_time(figs: dict, slave, used_s: tuple[float, float]) -> None:
    """Every time axis spans the slave's samples in the record's own time, the stretch the
    estimate used (used_s: the master's span) marked at its times and the record outside
    it shaded, the estimate drawn at its own times."""
    span = (slave.t_s[0], slave.t_s[-1])
    shown = set(TIME_FIGURES) & set(figs)
    assert {"imu.png", "bias_acc.png", "bias_gyro.png"} <= shown
    for name in shown:
        for ax in figs[name].axes:
            np.testing.assert_allclose(ax.get_xlim(), span, rtol=0, atol=1e-9, err_msg=name)
            # the stretch's ends marked at its times
            ends = [ln.get_xdata()[0] for ln in ax.lines if ln.get_gid() == plots.STRETCH_LABEL]
            np.testing.assert_allclose(ends, used_s, rtol=0, atol=1e-9, err_msg=name)
            # the record outside it shaded: span start to stretch start, stretch end to span end
            # (extents in data x: axvspan is a Rectangle or a Polygon, by matplotlib version;
            # 1e-6 s: the round trip through display coordinates)
            boxes = sorted(tuple(ax.transData.inverted().transform(p.get_window_extent())[:, 0])
                           for p in ax.patches if p.get_gid() == plots.OUTSIDE_LABEL)
            np.testing.assert_allclose(boxes, [(span[0], used_s[0]), (used_s[1], span[1])], rtol=0, atol=1e-6,
                                       err_msg=name)
    for name in ("imu.png", "bias_gyro.png"):                          # each named once in the legend
        texts = legend_texts(figs[name])
        assert texts.count(plots.STRETCH_LABEL) == 1 and texts.count(plots.OUTSIDE_LABEL) == 1, texts
    x = figs["bias_gyro.png"].axes[-1].lines[0].get_xdata()          # the estimate, right column
    # at its own times: from the stretch's first epochs (within 1 s; an axis restarted at the
    # stretch would draw it at 0, the stretch's start off)
    assert used_s[0] <= x[0] < x[-1] <= used_s[1] and x[0] < used_s[0] + 1.0
    x = figs["imu.png"].axes[0].lines[0].get_xdata()
    np.testing.assert_allclose((x[0], x[-1]), span, rtol=0, atol=1e-9)


@pytest.mark.slow  # over a second: an estimate and five figures laid out
def test_a_stretch_of_a_record_is_drawn_in_the_records_own_time(short_sim):
    from aligner import estimate

    master, slave = shifted(short_sim, 100.0, (101.5, 105.0))
    res = estimate(master, slave, method="differential")
    used = (master.nav.t_s[0], master.nav.t_s[-1])
    t = res.series[C.TIME]
    assert used[0] <= t[0] < t[-1] <= used[1]           # the estimate ran on the stretch alone
    figs = plots.record_figures(res, master, slave)
    try:
        check_record_time(figs, slave, used)
    finally:
        close_all(figs)


EVENTS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ulog" / "sample_px4_events.ulg"


@pytest.mark.slow  # a few seconds: a PX4 log read and estimated
# this log's differential result is flagged inconsistent (docs/real-data.md); its figures are the point here
@pytest.mark.filterwarnings("ignore:.*flagged inconsistent:aligner.records.plausibility.PlausibilityWarning")
@pytest.mark.skipif(not EVENTS.exists(), reason=f"PX4 sample log not found: {EVENTS} (../shared absent)")
def test_a_ulog_is_drawn_in_its_own_time_with_the_stretch_shaded():
    from aligner import estimate
    from aligner.io.ulog import read_ulog

    rec = read_ulog(EVENTS)
    res = estimate(rec.master, rec.slave, method="differential")
    used = (rec.master.nav.t_s[0], rec.master.nav.t_s[-1])      # the valid, reset-free stretch read
    assert used[0] > rec.slave.t_s[0] + 1.0             # this log's stretch starts well after the log
    t = res.series[C.TIME]
    assert used[0] <= t[0] < t[-1] <= used[1]
    figs = plots.record_figures(res, rec.master, rec.slave)
    try:
        check_record_time(figs, rec.slave, used)
        check_units(figs)
    finally:
        close_all(figs)
