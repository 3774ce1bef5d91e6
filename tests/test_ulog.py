"""PX4 ULog reader: field and frame mapping on synthetic topics, and the three sample logs
of ../shared/data/ulog (skipped with a message when the shared folder is absent)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from aligner import estimate
from aligner.core.earth import radii_m
from aligner.core.errors import InputError
from aligner.io.ulog import (
    apply_reference_flags,
    ekf2_sensor_bias,
    imu_from_sensor_combined,
    imu_from_vehicle_imu,
    nav_from_ulog_topics,
    read_imu,
    read_ulog,
    rpy_from_quaternion,
    seconds,
    stretch_notes,
)
from aligner.records.gaps import bridge_means, classify, gap_counts
from aligner.results.result import EstimateResult

ULOG = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ulog"
SAMPLE = ULOG / "sample.ulg"
EVENTS = ULOG / "sample_px4_events.ulg"
TAGGED = ULOG / "sample_logging_tagged_and_default_params.ulg"
needs_logs = pytest.mark.skipif(not SAMPLE.exists(), reason=f"PX4 sample logs not found in {ULOG} (../shared absent)")
EPS = np.finfo(float).eps


# --- synthetic topics ------------------------------------------------------------------------
def test_time_is_integer_microseconds_since_the_log_start():
    start = 1_710_773_350_000_123
    t = seconds(np.array([start, start + 4000, start + 31_000_000], dtype=np.uint64), start)
    np.testing.assert_array_equal(t, [0.0, 0.004, 31.0])


def test_quaternion_scalar_first_body_to_ned():
    a = 0.7
    # a rotation by a about down (z) is a yaw of a; about x a roll
    q = np.array([[np.cos(a / 2), 0, 0, np.sin(a / 2)], [np.cos(a / 2), np.sin(a / 2), 0, 0]])
    np.testing.assert_allclose(rpy_from_quaternion(q), [[0, 0, a], [a, 0, 0]], atol=4 * EPS)


def _combined(n=50, step_us=4000, drop=()):
    t = np.arange(n, dtype=np.int64) * step_us + 10_000
    keep = np.ones(n, dtype=bool)
    keep[list(drop)] = False
    d = {"timestamp": t[keep].astype(np.uint64), "accelerometer_timestamp_relative": np.zeros(keep.sum(), np.int32)}
    k = np.arange(n)[keep]
    for i in range(3):
        d[f"gyro_rad[{i}]"] = (0.01 * (i + 1) * k).astype(np.float32)
        d[f"accelerometer_m_s2[{i}]"] = np.full(keep.sum(), [0.1, -0.2, -9.8][i], np.float32)
    return d


def test_sensor_combined_mapping_and_drop_out_left_to_the_estimate():
    notes = {}
    imu = imu_from_sensor_combined(_combined(drop=(20, 21, 22)), 10_000, notes=notes)
    assert imu.samples == "mean-prev"  # means over gyro_integral_dt ending at the stamp
    # the reader keeps the samples as logged: one 16-ms step, nothing invented, no count of its own
    assert imu.t_s.size == 47 and np.diff(imu.t_s).max() == pytest.approx(0.016, abs=1e-15)
    assert "gaps" not in notes and notes["median_step_s"] == pytest.approx(0.004, abs=1e-15)
    # the estimate's bridging (aligner.records.gaps, the rule of every record) puts the three back:
    # at the 4-ms step (evenly spaced in the 16-ms step), linear in between, flagged
    h, drop, _, missing = classify(imu.t_s, 0.1)
    bridged = bridge_means(imu, drop, missing)
    np.testing.assert_allclose(np.diff(bridged.t_s), 0.004, rtol=0, atol=1e-15)
    np.testing.assert_allclose(bridged.w_ib_b_radps[:, 1], 0.02 * np.arange(50), rtol=1e-6)  # float32 data
    np.testing.assert_allclose(bridged.f_b_mps2[0], [0.1, -0.2, -9.8], rtol=1e-7)
    assert np.flatnonzero(bridged.bridged).tolist() == [20, 21, 22]
    with pytest.raises(InputError, match=r"sensor_combined.timestamp.*1 drop-out.*0.016 s long"):
        imu_from_sensor_combined(_combined(drop=(20, 21, 22)), 10_000, gaps="error")
    d = _combined()
    d["accelerometer_timestamp_relative"][5] = 800
    with pytest.raises(InputError, match=r"x.ulg: field 'sensor_combined.accelerometer_timestamp_relative': sample 5: .*800 us"):
        imu_from_sensor_combined(d, 10_000, path="x.ulg")


def test_stretch_notes_say_what_is_used_and_left_out():
    t = np.arange(0.0, 10.0, 0.5)             # slave 0 .. 9.5 s, 20 samples
    st = stretch_notes(t, np.array([2.2, 5.0, 7.1]))
    assert st["used_s"] == [2.5, 7.0] and st["samples_used"] == 10
    assert st["before_s"] == [0.0, 2.0] and st["samples_before"] == 5
    assert st["after_s"] == [7.5, 9.5] and st["samples_after"] == 5
    # a master IMU narrows it further; a stretch covering the slave leaves nothing out
    assert stretch_notes(t, np.array([2.2, 7.1]), np.array([3.0, 6.0]))["used_s"] == [3.0, 6.0]
    whole = stretch_notes(t, np.array([-1.0, 20.0]))
    assert whole["before_s"] is None and whole["after_s"] is None and whole["samples_used"] == 20


def test_vehicle_imu_delta_over_own_dt_and_coverage():
    n = 100
    t = (np.arange(n) * 5000 + 1000).astype(np.uint64)
    d = {"timestamp_sample": t, "delta_angle_dt": np.full(n, 5000, np.uint16),
         "delta_velocity_dt": np.full(n, 5000, np.uint16),
         "gyro_device_id": np.full(n, 7), "accel_device_id": np.full(n, 7)}
    for i in range(3):
        d[f"delta_angle[{i}]"] = np.full(n, 0.001 * (i + 1))      # rad over 5 ms = 0.2 (i+1) rad/s
        d[f"delta_velocity[{i}]"] = np.full(n, -0.049 * (i == 2))  # m/s over 5 ms = -9.8 m/s^2
    notes = {}
    imu = imu_from_vehicle_imu(d, 1000, notes=notes)
    assert imu.samples == "mean-prev"
    np.testing.assert_allclose(imu.w_ib_b_radps[0], [0.2, 0.4, 0.6], rtol=1e-15)
    np.testing.assert_allclose(imu.f_b_mps2[0], [0, 0, -9.8], rtol=1e-15)
    assert notes["device_id"] == {"gyro": 7, "accel": 7}
    # logged at a tenth of the rate: the 5-ms deltas cover 10 % of the record
    sub = {k: v[::10] for k, v in d.items()}
    with pytest.raises(InputError, match=r"vehicle_imu\[0\].delta_angle_dt.*cover.*10 %"):
        imu_from_vehicle_imu(sub, 1000)


def test_local_position_to_geodetic_and_stretch_without_resets():
    n, m = 40, 80
    start = 0
    tp = (np.arange(n) * 100_000).astype(np.uint64)
    lpos = {"timestamp_sample": tp, "x": np.full(n, 111.0), "y": np.full(n, 50.0), "z": np.full(n, -20.0),
            "vx": np.zeros(n), "vy": np.zeros(n), "vz": np.zeros(n), "ref_lat": np.full(n, 47.0),
            "ref_lon": np.full(n, 8.0), "ref_alt": np.full(n, 400.0), "xy_valid": np.ones(n, np.int8),
            "v_xy_valid": np.ones(n, np.int8), "xy_global": np.ones(n, np.int8),
            "xy_reset_counter": np.where(np.arange(n) < 10, 0, 1)}
    att = {"timestamp_sample": (np.arange(m) * 50_000).astype(np.uint64),
           "q[0]": np.ones(m), "q[1]": np.zeros(m), "q[2]": np.zeros(m), "q[3]": np.zeros(m)}
    notes = {}
    nav = nav_from_ulog_topics(att, lpos, start, notes=notes)
    # the reset at sample 10 (t = 1 s) bounds the longest stretch: 1.0 .. 3.9 s
    assert nav.t_s[0] == pytest.approx(1.0) and nav.t_s[-1] == pytest.approx(3.9)
    h = 400.0 + 20.0
    r_n, r_e = radii_m(np.deg2rad(47.0))
    np.testing.assert_allclose(nav.h_m, h, rtol=1e-15)
    np.testing.assert_allclose(nav.lat_rad, np.deg2rad(47.0) + 111.0 / (r_n + h), rtol=1e-14)
    assert notes["horizontal_reference_valid"] is True
    # with vehicle_global_position, only where it has samples (no extrapolation)
    k = np.arange(20, 40)
    gpos = {"timestamp_sample": tp[k], "lat": np.full(20, 47.001), "lon": np.full(20, 8.0),
            "alt_ellipsoid": np.full(20, 450.0)}
    nav_g = nav_from_ulog_topics(att, lpos, start, gpos=gpos)
    assert nav_g.t_s[0] == pytest.approx(2.0) and nav_g.t_s[-1] == pytest.approx(3.9)
    np.testing.assert_allclose(nav_g.lat_rad, np.deg2rad(47.001), rtol=1e-15)
    np.testing.assert_allclose(nav_g.h_m, 450.0, rtol=1e-15)
    # "last" picks the stretch nearest the end, the same one here; "first" is no choice
    with pytest.raises(ValueError, match="stretch"):
        nav_from_ulog_topics(att, lpos, start, stretch="first")


# --- the sample logs -------------------------------------------------------------------------
@pytest.mark.slow
@needs_logs
def test_sample_ulg_drop_outs_handled_and_result_written_with_flags(tmp_path):
    rec = read_ulog(SAMPLE)
    # the reader leaves the log's drop-outs as they are: its longest step is the 65-ms one
    assert np.diff(rec.slave.t_s).max() == pytest.approx(0.0648, abs=5e-4)
    with pytest.raises(InputError, match="sample.ulg:.*sensor_combined.timestamp.*8 drop-out"):
        read_ulog(SAMPLE, gaps="error")
    assert rec.notes["nav"]["horizontal_reference_valid"] is False
    res = apply_reference_flags(estimate(rec.master, rec.slave, method="differential"), rec.notes)
    # one account: the log's known drop-outs (8 steps longer than 8 ms, README of the logs),
    # bridged by the estimate, counted once per stream, and the counts add up to samples_bridged
    slave_gaps = [g for g in res.gaps if g["stream"] == "slave"]
    assert len(slave_gaps) == 8 and all(g["action"] == "bridged" and g["length_s"] > 0.008 for g in slave_gaps)
    counts = gap_counts(res.gaps)
    assert counts["slave"]["drop_outs_bridged"] == 8
    assert counts["slave"]["samples_bridged"] == sum(g["missing"] for g in slave_gaps)
    assert counts["slave"]["samples_bridged"] + counts["master"]["samples_bridged"] == res.samples_bridged
    # the segment is the span used: the slave inside the master's stretch, as the notes say
    st = rec.notes["stretch"]
    assert [res.segments[0]["start_s"], res.segments[-1]["end_s"]] == st["used_s"]
    assert st["used_s"][1] <= rec.notes["nav"]["master_interval_s"][1] and st["samples_after"] > 0
    out = tmp_path / "result.json"
    res.save_json(out)
    d = json.loads(out.read_text())
    assert d["observable"]["bias_acc"] == [False, False, False]
    assert d["bias_acc_mps2"] == [None, None, None]
    assert all(np.isfinite(d["bias_gyro_radps"]))
    assert "horizontal" in d["extra"]["ulog"]["nav"]["horizontal_reference_note"]
    EstimateResult.from_json(out.read_text())  # and it reads back


@needs_logs
def test_low_rate_instances_refused_with_the_reason():
    with pytest.raises(InputError, match=r"vehicle_imu\[1\].*cover"):
        read_imu(TAGGED, 1)


@pytest.mark.slow
@needs_logs
def test_gyro_biases_agree_with_ekf2_on_the_sitl_log():
    rec = read_ulog(EVENTS, stretch="last")
    res = estimate(rec.master, rec.slave, method="differential")
    ekf = ekf2_sensor_bias(EVENTS, rec.notes["slave"]["device_id"]["gyro"])
    assert ekf["gyro_device_id"] == 1310988
    # EKF2's attitude integrates the same IMU corrected by its bias: within 3 combined sigma
    comb = np.hypot(res.sigma_bias_gyro_radps, ekf["sigma_bias_gyro_radps"])
    assert np.all(np.abs(res.bias_gyro_radps - ekf["bias_gyro_radps"]) < 3 * comb)


@pytest.mark.slow
@needs_logs
def test_events_log_segment_is_the_stretch_and_the_rest_is_said_left_out():
    rec = read_ulog(EVENTS)                   # the longest stretch: GPS fusion resets bound it
    res = estimate(rec.master, rec.slave, method="differential")
    st = rec.notes["stretch"]
    t = rec.slave.t_s
    # the log's IMU runs 0.008 .. 31.1 s; the segment is the part inside the stretch only
    assert [res.segments[0]["start_s"], res.segments[-1]["end_s"]] == st["used_s"]
    assert st["log_s"] == [float(t[0]), float(t[-1])]
    t0, t1 = rec.notes["nav"]["master_interval_s"]
    assert t0 <= st["used_s"][0] and st["used_s"][1] <= t1 and t0 > t[0] + 1.0 and t1 < t[-1] - 1.0
    # every slave sample is either used, or left out before or after, and said so
    assert st["samples_before"] + st["samples_used"] + st["samples_after"] == t.size
    assert st["before_s"][1] < st["used_s"][0] and st["after_s"][0] > st["used_s"][1]
    assert res.segments[0]["epochs"] == st["samples_used"]   # no drop-out bridged in this stretch
