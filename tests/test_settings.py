"""The one settings contract (aligner.core.settings): every method's settings are documented,
checked alike, and garbage is refused with a message naming the setting."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aligner.cli.main import main
from aligner.core import settings as S
from aligner.estimators import registry as R

METHODS = ("differential", "windowed", "imu", "kalman")


@pytest.mark.parametrize("method", METHODS)
def test_every_setting_is_documented_and_round_trips(method):
    cls = R.settings_class(method)
    rows = R.describe(method)
    assert [r["name"] for r in rows] == list(cls.names())
    for r in rows:
        assert r["doc"] and r["allowed"], r["name"]
    default = cls()
    assert cls.from_kwargs(**default.to_dict()) == default
    assert dataclasses.is_dataclass(default)
    with pytest.raises(dataclasses.FrozenInstanceError):
        default.__setattr__(cls.names()[0], None)


@pytest.mark.parametrize("method", ("windowed", "imu", "kalman"))
def test_grade_is_a_setting_of_every_method_that_uses_it(method):
    assert "grade" in R.settings_class(method).names()
    with pytest.raises(ValueError, match="grade must be one of"):
        R.settings_class(method).from_kwargs(grade="military")


@pytest.mark.parametrize("kwargs, name", [
    ({"lowpass_growth": 1e308}, "lowpass_growth"),
    ({"lowpass_tau_s": 1e-300}, "lowpass_tau_s"),
    ({"lowpass_tau_s": math.nan}, "lowpass_tau_s"),
    ({"lowpass_tau_s": math.inf}, "lowpass_tau_s"),
    ({"lowpass_tau_s": True}, "lowpass_tau_s"),            # a bool is not a number
    ({"differentiator": "savgol", "savgol_polyorder": 50}, "savgol_polyorder"),
    ({"savgol_polyorder": 2.5}, "savgol_polyorder"),
    ({"misalignment_order": True}, "misalignment_order"),   # not taken as 1
    ({"feedback_interval_s": -1.0}, "feedback_interval_s"),
    ({"savgol_window_s": 0.0}, "savgol_window_s"),
    ({"solve": "magic"}, "solve"),
])
def test_differential_garbage_is_refused_naming_the_setting(kwargs, name):
    with pytest.raises(ValueError, match=f"^{name} must be"):
        S.DifferentialSettings.from_kwargs(**kwargs)


@pytest.mark.parametrize("method, kwargs, name", [
    ("windowed", {"window_s": -2.0}, "window_s"),
    ("windowed", {"max_iter": True}, "max_iter"),
    ("windowed", {"vrw_mps_rts": [1e-3, math.nan, 1e-3]}, "vrw_mps_rts"),
    ("windowed", {"estimate_lever_arm": 1}, "estimate_lever_arm"),   # a number is not a flag
    ("imu", {"update_interval_s": 0.0}, "update_interval_s"),
    ("imu", {"arw_rad_rts": [1e-5, 1e-5]}, "arw_rad_rts"),
    ("kalman", {"passes": True}, "passes"),
    ("kalman", {"sigma_velocity_mps": -1.0}, "sigma_velocity_mps"),
    ("kalman", {"measurements": "velocity+velocity"}, "measurements"),
    ("kalman", {"sigma_misalignment_rad": 0.0}, "sigma_misalignment_rad"),
    # a zero white-noise density is refused by every method alike (settings.WHITE_NOISE_DENSITY)
    ("windowed", {"arw_rad_rts": 0.0}, "arw_rad_rts"),
    ("kalman", {"arw_rad_rts": 0.0}, "arw_rad_rts"),
    ("kalman", {"vrw_mps_rts": [1e-3, 0.0, 1e-3]}, "vrw_mps_rts"),
])
def test_other_methods_refuse_garbage_naming_the_setting(method, kwargs, name):
    with pytest.raises(ValueError, match=f"^{name} must be"):
        R.settings_class(method).from_kwargs(**kwargs)


def test_names_in_use_keep_working_and_cli_strings_are_taken():
    s = S.DifferentialSettings.from_kwargs(misalignment_order="2", lowpass_tau_s=1, feedback_interval_s=None)
    assert s.misalignment_order == 2 and s.lowpass_tau_s == 1
    assert S.DifferentialSettings().lowpass_tau_s == S.LOWPASS_TAU_S == 0.75
    assert S.DifferentialSettings().lowpass_growth == S.LOWPASS_GROWTH == 0.2
    with pytest.raises(ValueError, match="unknown differential setting.*known: "):
        S.DifferentialSettings.from_kwargs(lowpass_tau=1.0)


def test_list_settings_prints_every_setting(capsys):
    assert main(["estimate", "--list-settings", "windowed"]) == 0
    out = capsys.readouterr().out
    for name in S.WindowedSettings.names():
        assert f"  {name}" in out
    assert "window_s [s] = 10.0; a number in [0.0001, 1e+06]" in out
    assert main(["estimate", "--list-settings"]) == 0
    out = capsys.readouterr().out
    assert all(f"settings of method {m}" in out for m in METHODS)
    assert main(["estimate", "--list-settings", "nope"]) == 2


def test_docs_settings_md_is_what_list_settings_prints(capsys):
    """docs/settings.md holds the output of `aligner estimate --list-settings`: regenerate it
    when a setting changes (the block between the ```text fences)."""
    from pathlib import Path

    assert main(["estimate", "--list-settings"]) == 0
    out = capsys.readouterr().out.strip()
    doc = (Path(__file__).resolve().parent.parent / "docs" / "settings.md").read_text(encoding="utf-8")
    block = doc.split("```text\n", 1)[1].split("```", 1)[0].strip()
    assert block == out


@pytest.mark.parametrize("strict", [True, False])
def test_vector3_plain_float_check_decides_as_the_numpy_check(strict):
    # float_components' Python comparisons against the numpy path on the same float64
    # values: an object array carries them to the numpy path unchanged
    hi = 10.0
    check = S.vector3(strict=strict, hi=hi)
    edges = [0.0, -0.0, 5e-324, 1e-300, 1.0, hi, math.nextafter(hi, math.inf), -1e-300, math.nan, math.inf, -math.inf]

    def outcome(value):
        """"ok", or the refusal's message up to the value it quotes"""
        try:
            check("x", value)
        except ValueError as exc:
            return str(exc).split(", got")[0]
        return "ok"

    for v in edges:
        assert S.float_components(v) == [v] or math.isnan(v)
        assert outcome(v) == outcome(np.array([v], dtype=object)), v
        for triple in ([1.0, v, 2.0], [v, v, v]):
            fast = np.array(triple)
            assert S.float_components(fast) is not None and S.float_components(np.array(triple, dtype=object)) is None
            assert outcome(fast) == outcome(np.array(triple, dtype=object)), triple
            assert outcome(list(triple)) == outcome(tuple(triple)) == outcome(fast)
    assert check("x", (1.0, 2.0, 3.0)) == [1.0, 2.0, 3.0]       # a tuple is kept as a list, as before
