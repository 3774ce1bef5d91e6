"""aligner.results.result.EstimateResult: the result JSON of docs/formulation.md section 7."""
from __future__ import annotations

import json

import numpy as np
import pytest

from aligner.core import columns as C
from aligner.io import csv_files as io
from aligner.results.result import EstimateResult


def _strict_loads(text: str):
    """json.loads that refuses NaN / Infinity tokens (they are not JSON)."""
    def bad(token):
        raise AssertionError(f"non-JSON token {token} in output")
    return json.loads(text, parse_constant=bad)


def full_result(**over) -> EstimateResult:
    rng = np.random.default_rng(7)
    n = 20
    series = {c: rng.normal(0, 1e-3, n) for c in C.SERIES_BIAS}
    series[C.TIME] = np.arange(n) * 0.5
    series.update({c: rng.random(n) * 1e-4 for c in C.SERIES_SIGMA})
    kw = dict(
        bias_acc_mps2=rng.normal(0, 1e-3, 3), bias_gyro_radps=rng.normal(0, 1e-6, 3),
        sigma_bias_acc_mps2=rng.random(3) * 1e-4, sigma_bias_gyro_radps=rng.random(3) * 1e-7,
        method="windowed",
        observable={"bias_acc": [True, True, True], "bias_gyro": [True, True, True],
                    "misalignment": [True, True, True], "lever_arm": [True, True, False],
                    "time_offset": True},
        settings={"window_s": np.float64(60.0), "imu_samples": "mean-prev", "iterations": np.int64(4),
                  "weights": np.array([1.0, 2.0])},
        series=series,
        misalignment_rad=rng.normal(0, 1e-3, 3), sigma_misalignment_rad=rng.random(3) * 1e-5,
        lever_arm_m=np.array([0.5, -0.2, np.nan]), sigma_lever_arm_m=np.array([0.01, 0.02, np.nan]),
        time_offset_s=0.0123, sigma_time_offset_s=1e-4,
        extra={"sigma_note": "sqrt diag (J^T W J)^-1", "eps_series": np.zeros((2, 3))},
    )
    kw.update(over)
    return EstimateResult(**kw)


def test_json_has_section_7_keys():
    d = _strict_loads(full_result().to_json())
    expected = {C.RESULT_BIAS_ACC, C.RESULT_BIAS_GYRO, C.RESULT_SIGMA_ACC, C.RESULT_SIGMA_GYRO,
                C.RESULT_METHOD, C.RESULT_SETTINGS, C.RESULT_OBSERVABLE,
                C.RESULT_MISALIGNMENT, C.RESULT_SIGMA_MISALIGNMENT, C.RESULT_LEVER_ARM,
                C.RESULT_SIGMA_LEVER_ARM, C.RESULT_TIME_OFFSET, C.RESULT_SIGMA_TIME_OFFSET,
                C.RESULT_EXTRA}
    assert set(d) == expected
    # the literal names of docs/formulation.md section 7
    assert {"bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps",
            "method", "observable", "misalignment_rad", "lever_arm_m", "time_offset_s",
            "sigma_misalignment_rad", "sigma_lever_arm_m", "sigma_time_offset_s"} <= set(d)
    for k in (C.RESULT_BIAS_ACC, C.RESULT_BIAS_GYRO, C.RESULT_SIGMA_ACC, C.RESULT_SIGMA_GYRO):
        assert len(d[k]) == 3 and all(isinstance(v, float) for v in d[k])
    assert d[C.RESULT_OBSERVABLE]["bias_acc"] == [True, True, True]
    assert d[C.RESULT_OBSERVABLE]["time_offset"] == [True]
    assert isinstance(d[C.RESULT_TIME_OFFSET], float)
    assert d[C.RESULT_SETTINGS] == {"window_s": 60.0, "imu_samples": "mean-prev", "iterations": 4,
                                    "weights": [1.0, 2.0]}


def test_minimal_json_has_no_optional_keys():
    r = EstimateResult(np.zeros(3), np.zeros(3), np.ones(3), np.ones(3), "imu",
                       {"bias_acc": [1, 1, 1], "bias_gyro": [1, 1, 1]})
    d = _strict_loads(r.to_json())
    assert set(d) == {C.RESULT_BIAS_ACC, C.RESULT_BIAS_GYRO, C.RESULT_SIGMA_ACC, C.RESULT_SIGMA_GYRO,
                      C.RESULT_METHOD, C.RESULT_SETTINGS, C.RESULT_OBSERVABLE, C.RESULT_EXTRA}


@pytest.mark.parametrize("include_series", [False, True])
def test_json_round_trip_exact(include_series):
    r = full_result()
    text = r.to_json(include_series=include_series)
    back = EstimateResult.from_json(text)
    for key in (C.RESULT_BIAS_ACC, C.RESULT_BIAS_GYRO, C.RESULT_SIGMA_ACC, C.RESULT_SIGMA_GYRO,
                C.RESULT_MISALIGNMENT, C.RESULT_SIGMA_MISALIGNMENT, C.RESULT_LEVER_ARM,
                C.RESULT_SIGMA_LEVER_ARM):
        a, b = getattr(r, key), getattr(back, key)
        # JSON floats are written with repr: the same float64 bits come back; NaN <-> null
        assert a.tobytes() == b.tobytes(), key
    assert back.time_offset_s == r.time_offset_s and back.sigma_time_offset_s == r.sigma_time_offset_s
    assert back.method == r.method
    assert back.observable == r.observable
    assert back.settings == {"window_s": 60.0, "imu_samples": "mean-prev", "iterations": 4,
                             "weights": [1.0, 2.0]}
    assert back.extra["sigma_note"] == r.extra["sigma_note"]
    np.testing.assert_array_equal(back.extra["eps_series"], r.extra["eps_series"])
    if include_series:
        assert set(back.series) == set(r.series)
        for c in r.series:
            assert back.series[c].tobytes() == r.series[c].tobytes()
    else:
        assert back.series == {}
    assert back.to_json(include_series=include_series) == text  # and round again


def test_unobservable_nan_written_as_null():
    r = full_result()
    d = _strict_loads(r.to_json())
    assert d[C.RESULT_LEVER_ARM][2] is None and d[C.RESULT_SIGMA_LEVER_ARM][2] is None
    assert d[C.RESULT_OBSERVABLE]["lever_arm"] == [True, True, False]
    assert np.isnan(EstimateResult.from_json(r.to_json()).lever_arm_m[2])


def test_nan_on_observable_axis_is_an_error():
    with pytest.raises(ValueError, match=r"bias_gyro_radps\[1\] is nan but the axis is flagged observable"):
        full_result(bias_gyro_radps=np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"sigma_bias_acc_mps2\[0\] is inf"):
        full_result(sigma_bias_acc_mps2=np.array([np.inf, 1.0, 1.0]))
    with pytest.raises(ValueError, match="time_offset_s"):
        full_result(sigma_time_offset_s=None)  # no sigma for an observable unknown
    r = full_result()
    r.bias_acc_mps2[2] = np.nan  # set after construction: caught before writing
    with pytest.raises(ValueError, match="flagged observable"):
        r.to_json()


def test_observable_must_cover_reported_unknowns():
    obs = {"bias_acc": [True] * 3, "bias_gyro": [True] * 3, "misalignment": [True] * 3,
           "lever_arm": [True] * 3}  # no time_offset entry
    with pytest.raises(ValueError, match="no 'time_offset' entry"):
        full_result(observable=obs)
    with pytest.raises(ValueError, match=r"observable\['bias_acc'\] must have 3"):
        full_result(observable=dict(obs, bias_acc=[True, True], time_offset=[True]))


def test_shapes_and_negative_sigma_checked():
    with pytest.raises(ValueError, match="must have 3 element"):
        full_result(bias_acc_mps2=np.zeros(2))
    with pytest.raises(ValueError, match="negative sigma"):
        full_result(sigma_bias_gyro_radps=np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="series column 'bias_acc_x' is not one of"):
        full_result(series={"bias_acc_x": np.zeros(3)})


def test_settings_must_be_serialisable():
    r = full_result(settings={"callback": object()})
    with pytest.raises(TypeError, match="settings.callback"):
        r.to_json()


def test_save_json_and_series(tmp_path):
    r = full_result()
    r.save_json(tmp_path / "result.json")
    back = EstimateResult.from_json((tmp_path / "result.json").read_text())
    assert back.bias_acc_mps2.tobytes() == r.bias_acc_mps2.tobytes()
    r.save_series(tmp_path / "series.csv")
    header = (tmp_path / "series.csv").read_text().splitlines()[0].split(",")
    assert header == list(C.SERIES + C.SERIES_SIGMA)
    s = io.load_series(tmp_path / "series.csv")
    for c in r.series:
        assert s[c].tobytes() == r.series[c].tobytes()


def test_from_json_rejects_unknown_or_missing_keys():
    d = _strict_loads(full_result().to_json())
    with pytest.raises(ValueError, match="unknown result keys"):
        EstimateResult.from_dict(dict(d, bias_accel=[0, 0, 0]))
    del d[C.RESULT_METHOD]
    with pytest.raises(ValueError, match="lacks 'method'"):
        EstimateResult.from_dict(d)


def test_build_result_flags_hides_and_keeps_details():
    """The one result builder: an unknown without flags is observable where value and
    sigma are finite; a value on an axis flagged unobservable becomes NaN (null in JSON),
    its sigma stays; details never reach the JSON; a misspelt unknown is refused."""
    from aligner.results.result import bias_series, build_result

    t = np.linspace(0.0, 1.0, 5)
    est = np.arange(30.0).reshape(5, 6)
    res = build_result(
        "test", bias_acc_mps2=[1.0, np.nan, 3.0], bias_gyro_radps=[4.0, 5.0, 6.0],
        sigma_bias_acc_mps2=[0.1, 0.2, 0.3], sigma_bias_gyro_radps=[0.4, 0.5, 0.6],
        observable={"bias_gyro": [True, False, True]}, time_offset_s=0.01, sigma_time_offset_s=0.001,
        series=bias_series(t, est, 0.1 * est), details={"every": "epoch"})
    assert res.observable == {"bias_gyro": [True, False, True], "bias_acc": [True, False, True],
                              "time_offset": [True]}
    assert np.isnan(res.bias_gyro_radps[1]) and res.sigma_bias_gyro_radps[1] == 0.5
    assert res.time_offset_s == 0.01 and res.details == {"every": "epoch"}
    d = json.loads(res.to_json(include_series=True))
    assert d["bias_gyro_radps"] == [4.0, None, 6.0] and "details" not in d
    assert d["series"][C.SERIES_BIAS[1]] == est[:, 1].tolist()
    with pytest.raises(TypeError, match="lever_arm"):
        build_result("test", bias_acc_mps2=[0, 0, 0], bias_gyro_radps=[0, 0, 0], sigma_bias_acc_mps2=[1, 1, 1],
                     sigma_bias_gyro_radps=[1, 1, 1], lever_arm=[0, 0, 0])


def test_provenance_round_trips_through_json():
    from aligner.results.result import EstimateResult

    prov = {"aligner_version": "0.1.0", "inputs": [{"role": "log", "path": "a.ulg", "sha256": "ab" * 32}],
            "settings": {"options": {"log": "a.ulg"}}, "time_utc": "2026-12-15T16:00:00Z"}
    res = EstimateResult(bias_acc_mps2=[1e-3, 2e-3, 3e-3], bias_gyro_radps=[1e-6, 2e-6, 3e-6],
                         sigma_bias_acc_mps2=[1e-4] * 3, sigma_bias_gyro_radps=[1e-7] * 3, method="differential",
                         observable={"bias_acc": [True] * 3, "bias_gyro": [True] * 3}, provenance=prov)
    d = json.loads(res.to_json())
    assert d["provenance"] == prov
    assert EstimateResult.from_json(res.to_json()).provenance == prov
    # an empty provenance is not written (results built in memory)
    res.provenance = {}
    assert "provenance" not in json.loads(res.to_json())


def test_input_files_sha256_is_the_hash_of_their_bytes(tmp_path):
    # a file of several read buffers and an odd tail, an empty one: the provenance's hash
    # (aligner.results.provenance.sha256_file) is hashlib's of the whole bytes
    import hashlib

    from aligner.results.provenance import input_record

    data = np.random.default_rng(1).integers(0, 256, (1 << 20) + 12345, dtype=np.uint8).tobytes()
    for name, payload in (("big.bin", data), ("empty.csv", b"")):
        (tmp_path / name).write_bytes(payload)
        rec, = input_record("master", tmp_path / name)
        assert rec["sha256"] == hashlib.sha256(payload).hexdigest() and rec["bytes"] == len(payload)


def test_result_text_is_json_dumps_byte_for_byte():
    # aligner.results.json_text writes what json.dumps(indent=2, allow_nan=False) writes:
    # the edge values of every JSON type, empty and nested containers, rows of numbers
    import json

    from aligner.results import json_text

    rows = [[0.1 * 3, -0.0, 1e-300], [1e16, 5e-324, 2.5], [1, 2, 3], [], [True, 1, 1.0], [None, "a"]]
    cases = [
        {"a": rows, "b": {}, "c": [[], {}], "d": "é\n\"x\"", "e": (1.0, 2), "f": {"g": [{"h": None}]}},
        [1.7976931348623157e308, -2**70, False, {"": ""}], {}, [], "text", 3, 2.0, None, True,
        {"series": np.linspace(0, 1, 7).tolist(), "rows": np.arange(12.0).reshape(4, 3).tolist()},
        [np.float64(0.1), np.float64(1e-5)], {1: "int key"}, {"x": (1, [2.0, (3,)])},
        # lists of rows (the series of vectors, written in one pass) and what is not one
        [[0.5], [1.5]], [[1.0, 2.0], [3.0]], [[1.0, 2], [3.0, 4.0]], [[1.0, 2.0], (3.0, 4.0)], [[], []],
        [[1.0, np.float64(2.0)]], {"m": [[1e-20, -3.0, 7.25]] * 5, "n": [[True, 1.0]]},
    ]
    for obj in cases:
        for indent in (2, 4):
            assert json_text.dumps(obj, indent) == json.dumps(obj, indent=indent, allow_nan=False), obj
    for bad in ([1.0, float("nan")], {"x": [[float("inf")]]}, -float("inf"), [[1.0, 2.0], [float("nan"), 3.0]]):
        with pytest.raises(ValueError):
            json_text.dumps(bad)
    with pytest.raises(TypeError):
        json_text.dumps({"x": object()})
    res = EstimateResult(bias_acc_mps2=[1e-3, 2e-3, np.nan], sigma_bias_acc_mps2=[1e-4, 1e-4, np.nan],
                         bias_gyro_radps=[1e-6, 2e-6, 3e-6], sigma_bias_gyro_radps=[1e-7, 1e-7, 1e-7],
                         observable={"bias_acc": [True, True, False], "bias_gyro": [True] * 3}, method="x",
                         extra={"rows": np.arange(30.0).reshape(10, 3), "t": np.linspace(0, 1, 10), "nan": np.nan,
                                "gap": np.array([[1.0, np.nan]]), "empty": np.zeros((0, 3))})
    d = res.to_dict()
    assert d["extra"]["rows"] == np.arange(30.0).reshape(10, 3).tolist() and d["extra"]["nan"] is None
    assert d["extra"]["gap"] == [[1.0, None]] and d["extra"]["empty"] == []
    assert res.to_json() == json.dumps(d, indent=2, allow_nan=False)
