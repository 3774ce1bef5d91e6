"""The settings of every method, in one contract (docs/formulation.md section 8).

Each method's settings are a frozen dataclass deriving from :class:`Settings`; every
field is declared with :func:`setting`, which records one line of documentation, the
unit, the allowed values and the check the value must pass. Names carry their units
(`lowpass_tau_s`, `arw_rad_rts`). The checks are shared by all methods and run on
construction, so garbage is refused with a message naming the setting:

    DifferentialSettings.from_kwargs(lowpass_tau_s=1e-300)
    -> ValueError: lowpass_tau_s must be a number in [0.0001, 1e+06] s, got 1e-300

aligner.estimators.registry.settings_class(method) finds a method's class and
describe(method) lists its settings (what `aligner estimate --list-settings` prints);
`from_kwargs` builds settings from
keyword arguments (an unknown name is an error listing the known ones) and `to_dict`
gives them back as JSON-native values, in declaration order.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, ClassVar, Literal, get_args

import numpy as np

from .errors import did_you_mean, refuse
from .grades import FLEXURE_DAMPING, FLEXURE_FREQ_HZ, FLEXURE_SIGMA_RAD, GRADES  # noqa: F401  (FLEXURE_*: re-exported)

# ------------------------------------------------------------------------- allowed values
MisalignmentOrder = Literal["exact", 1, 2]
Differentiator = Literal["central", "savgol"]
Solve = Literal["nonlinear", "linear", "rootfinder"]
RootfinderPlugin = Literal["newton", "kinsol"]
LowpassInit = Literal["zero", "first"]
Filter = Literal["mean", "lowpass"]
Ins = Literal["batch", "streaming"]
Backend = Literal["python", "c"]
Window = Literal["batch", "growing", "sliding"]
Flexure = Literal["none", "gauss-markov"]
#: the gravity models a master INS may use (aligner.core.earth): WGS-84 Somigliana with the
#: second-order height term (aligner's own), Somigliana with a linear free-air term, and
#: normal gravity from the J2 expansion
Gravity = Literal["wgs84", "somigliana-linear", "j2"]
KalmanMode = Literal["feedforward", "feedback"]
#: the Kalman filter's covariance propagation: every IMU step, or once per measurement
#: interval (the interval's steps summed: docs/methods/kalman.md)
KalmanPropagation = Literal["step", "update"]
AttitudeForm = Literal["rotvec", "euler"]
KalmanMeasurement = Literal["velocity", "attitude", "position"]

#: the differential method's low-pass filter: time constant, s, and growth of the
#: schedule tau_k = max(tau, growth (t_k - t_0)) (aligner.estimators.differential, step 5). The
#: Python, streaming and C paths all take their defaults from here.
LOWPASS_TAU_S = 0.75
LOWPASS_GROWTH = 0.2

#: bounds of a duration setting, s: shorter than a 10 kHz IMU step, or longer than
#: ~11.6 days, is no record this toolkit aligns.
DURATION_MIN_S = 1e-4
DURATION_MAX_S = 1e6
#: largest schedule growth: tau_k = growth (t_k - t_0) with growth > 10 remembers ten
#: times the elapsed record, i.e. the filter no longer follows the data.
LOWPASS_GROWTH_MAX = 10.0
#: largest Savitzky-Golay polynomial order: beyond 6 the local fit rings on noise (and
#: the window must hold polyorder + 2 samples; the differentiator widens it to that).
SAVGOL_POLYORDER_MAX = 6
#: bound on a noise density or prior sigma (SI): beyond 1e3 (m/s/sqrt(s), rad/sqrt(s),
#: m/s^2, rad/s, m) no sensor is described.
MAGNITUDE_MAX = 1e3


# ------------------------------------------------------------------------- checks
Check = Callable[[str, Any], Any]


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def choice(allowed: tuple) -> Check:
    """The value is one of `allowed` (a bool is not the integer 1); the strings "1", "2"
    stand for the integers when those are allowed (a CLI value)."""
    def check(name, value):
        if isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        if isinstance(value, str) and value.isdigit() and int(value) in allowed:
            return int(value)
        if isinstance(value, (np.integer,)):
            value = int(value)
        if value not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        return value
    check.allowed = "one of " + ", ".join(map(str, allowed))  # type: ignore[attr-defined]  # a function attribute: the text describe() shows
    return check


def number(lo: float, hi: float, unit: str = "", *, lo_open: bool = False) -> Check:
    """A finite real number (not a bool) in [lo, hi] ((lo, hi] with lo_open)."""
    def check(name, value):
        ok = _is_number(value) and math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
        if not ok:
            span = f"({lo:g}, {hi:g}]" if lo_open else f"[{lo:g}, {hi:g}]"
            raise ValueError(f"{name} must be a number in {span}{' ' + unit if unit else ''}, got {value!r}")
        return value
    check.allowed = f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]"  # type: ignore[attr-defined]  # a function attribute: the text describe() shows
    return check


def integer(lo: int, hi: int) -> Check:
    """An integer (not a bool; a float with an integer value, e.g. 2.0 from JSON, is taken
    as that int) in [lo, hi]."""
    def check(name, value):
        if _is_number(value) and math.isfinite(value) and int(value) == value and lo <= value <= hi:
            return int(value)
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    check.allowed = f"an integer in [{lo}, {hi}]"  # type: ignore[attr-defined]  # a function attribute: the text describe() shows
    return check


def flag(name, value):
    """true or false (a number is not a flag)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


flag.allowed = "true or false"  # type: ignore[attr-defined]  # a function attribute: the text describe() shows


def float_components(value) -> list | None:
    """The components of a vector3 value as Python floats when it is plainly floats: a
    float, or a list, tuple or float64 array of 1 or 3 floats (the values the settings
    hold after a noise pass, arrays included); None for anything else (vector3's numpy
    check decides). The same float64 values numpy compares: the check's outcome is the
    same, without its half-dozen array calls per setting."""
    if isinstance(value, float):
        return [value]
    if isinstance(value, np.ndarray):
        return value.tolist() if value.dtype == np.float64 and value.shape in ((1,), (3,)) else None
    if type(value) in (list, tuple) and len(value) in (1, 3) and all(isinstance(v, float) for v in value):
        return list(value)
    return None


def vector3(*, strict: bool, hi: float = MAGNITUDE_MAX, unit: str = "") -> Check:
    """A number or 3 numbers (per axis x, y, z), finite, >= 0 (> 0 with strict), <= hi.
    The value is kept as given (a list stays a list), the check is on its 3 components."""
    def in_range(v: float) -> bool:
        return math.isfinite(v) and v >= 0 and not (strict and v == 0) and v <= hi

    def check(name, value):
        plain = float_components(value)
        if plain is not None:
            ok = all(in_range(v) for v in plain)
        else:
            bad = isinstance(value, (bool, np.bool_, str)) or (
                isinstance(value, (list, tuple, np.ndarray)) and any(isinstance(v, (bool, np.bool_, str)) for v in value))
            try:
                a = np.broadcast_to(np.asarray(value, dtype=float), (3,))
            except (TypeError, ValueError):
                bad = True
            if bad:
                raise ValueError(f"{name} must be a number or 3 numbers, got {value!r}")
            ok = bool(np.all(np.isfinite(a)) and not np.any(a < 0) and not (strict and np.any(a == 0))
                      and not np.any(a > hi))
        if not ok:
            raise ValueError(f"{name} must be {'positive' if strict else 'non-negative'}, finite and at most "
                             f"{hi:g}{' ' + unit if unit else ''}, got {value!r}")
        return list(value) if isinstance(value, tuple) else value
    check.allowed = f"a number or 3 numbers (x, y, z) in {'(0' if strict else '[0'}, {hi:g}]"  # type: ignore[attr-defined]  # a function attribute: the text describe() shows
    return check


def vec3(value) -> np.ndarray:
    """A checked vector3 setting as a (3,) float array (a scalar on every axis)."""
    return np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()


def optional(inner: Check) -> Check:
    """None, or a value `inner` accepts."""
    def check(name, value):
        return None if value is None else inner(name, value)
    check.allowed = "None or " + getattr(inner, "allowed", "a value")  # type: ignore[attr-defined]  # a function attribute: the text describe() shows
    return check


def grade_name(name, value):
    """A sensor grade of aligner.core.grades.GRADES."""
    if not isinstance(value, str) or value not in GRADES:
        raise ValueError(f"{name} must be one of {tuple(GRADES)}, got {value!r}")
    return value


grade_name.allowed = "one of " + ", ".join(GRADES)  # type: ignore[attr-defined]  # a function attribute: the text describe() shows


def duration(*, lo: float = DURATION_MIN_S) -> Check:
    """A positive duration, s, in [lo, DURATION_MAX_S]."""
    return number(lo, DURATION_MAX_S, "s")


def setting(default, doc: str, *, unit: str = "", check: Check, choices: tuple | None = None,
            factory: Callable | None = None):
    """A settings field: its default, one line of documentation, unit, allowed values
    (for a choice) and check."""
    meta = {"doc": doc, "unit": unit, "choices": choices, "check": check}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def choice_setting(default, doc: str, allowed_type) -> Any:
    """A field whose allowed values are those of a Literal type (written once there)."""
    allowed = get_args(allowed_type)
    return setting(default, doc, check=choice(allowed), choices=allowed)


#: the check of a white-noise density (vrw_mps_rts, arw_rad_rts), one rule for every
#: method: None, or a number or 3 numbers > 0. Zero is refused: every accelerometer and
#: gyro has white noise, and a zero density makes the least-squares weighting (1 / N^2)
#: singular and gives the Kalman filter no process noise in that channel, so it would
#: trust the slave INS there without bound.
WHITE_NOISE_DENSITY: Check = optional(vector3(strict=True))


# ------------------------------------------------------------------------- the base class
@dataclasses.dataclass(frozen=True)
class Settings:
    """Base of every method's settings: shared validation, from_kwargs, to_dict."""

    #: the method these settings belong to (a key of aligner.estimators.estimate.METHODS)
    METHOD: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check = f.metadata.get("check")
            if check is not None:
                object.__setattr__(self, f.name, check(f.name, getattr(self, f.name)))
        self.validate()

    def validate(self) -> None:
        """Checks that involve several settings (a subclass adds them)."""

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_kwargs(cls, **kwargs):
        """Settings from keyword arguments; an unknown name is a ValueError listing the known."""
        known = cls.names()
        unknown = sorted(set(kwargs) - set(known))
        if unknown:
            raise ValueError(unknown_settings_message(cls.METHOD, unknown, known))
        return cls(**kwargs)

    @classmethod
    def of(cls, settings=None, **defaults):
        """The settings a function was given as None (the defaults), an instance of cls
        (itself) or a mapping of names (from_kwargs, over `defaults`)."""
        if settings is None:
            return cls(**defaults)
        if isinstance(settings, cls):
            return settings
        return cls.from_kwargs(**{**defaults, **dict(settings)})

    def to_dict(self) -> dict:
        """{name: value} in declaration order (tuples as lists: JSON-native)."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def describe(cls) -> list[dict]:
        """One row per setting: name, unit, default, choices (a choice's values, else
        None), allowed (the values the check accepts, as text), doc."""
        rows = []
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[operator]  # setting() gives each field a default or a factory
            rows.append(dict(name=f.name, unit=f.metadata.get("unit", ""), default=default,
                             choices=f.metadata.get("choices"),
                             allowed=getattr(f.metadata.get("check"), "allowed", ""),
                             doc=f.metadata.get("doc", "")))
        return rows


def unknown_settings_message(method: str, unknown, known) -> str:
    """"unknown METHOD setting 'x'; did you mean 'y'? known: ..." for names `unknown`."""
    near = "".join(did_you_mean(u, known) for u in unknown)
    names = ", ".join(map(repr, unknown))
    return (f"unknown {method} setting{'s' if len(unknown) > 1 else ''} {names}{near}; known: "
            f"{', '.join(sorted(known))}")


def _plain(v):
    if isinstance(v, tuple):
        return list(v)
    return v


# ------------------------------------------------------------------------- the record
@dataclasses.dataclass(frozen=True)
class RecordSettings(Settings):
    """What every method shares about the record: drop-outs and gaps (aligner.records.gaps),
    segments of long records (aligner.estimators.segments), the series written, the gravity model."""

    max_gap_s: float = setting(
        0.1, "a step longer than this (or than 2.5 median steps, whichever is longer) is a gap: the record is "
        "split there into segments whose estimates are combined; shorter drop-outs are bridged", unit="s",
        check=duration())
    segment_s: float = setting(
        300.0, "longest segment: longer records are processed a segment at a time (bounded memory), the slave "
        "INS restarting from the master at each", unit="s", check=duration(lo=1.0))
    series_step_s: float | None = setting(
        None, "time step of the estimate series written, None = every epoch for records of up to 60,000 "
        "epochs, else at most 20,000 rows", unit="s", check=optional(duration()))
    gravity: Gravity = choice_setting(
        "wgs84", "gravity model of the slave INS, to match the master's: WGS-84 Somigliana with the "
        "second-order height term, Somigliana with a linear free-air term, or J2 normal gravity", Gravity)
    glitch_detection: bool = setting(
        True, "find single samples or short bursts (up to 3) that disagree with their neighbours and with the "
        "other sensor, leave them out (bridged as drop-outs) and list them under the result's glitches "
        "(aligner.records.glitches; docs/formats.md)", check=flag)
    glitch_false_alarm: float = setting(
        1e-3, "probability that a clean segment gets one glitch flagged (the threshold in sigma follows from it "
        "and the number of samples)", check=number(1e-12, 0.5, lo_open=False))
    glitch_max_fraction: float = setting(
        1e-3, "largest fraction of a stream's samples that may be glitched (never fewer than 10 samples); a segment with "
        "more is refused", check=number(0.0, 1.0))


# ------------------------------------------------------------------------- flexure
#: the flexure model's defaults, shared by every method that has one (windowed: the
#: nuisance; kalman: the flexure states): a second-order Gauss-Markov angle per axis,
#: theta'' + 2 zeta w_n theta' + w_n^2 theta = noise, of natural frequency
#: FLEXURE_FREQ_HZ (w_n = 2 pi f), damping ratio FLEXURE_DAMPING and standard deviation
#: FLEXURE_SIGMA_RAD: a wing's first bending modes are at a few Hz, lightly damped, and
#: move a pylon-mounted slave by about a milliradian.
#: (aligner.core.grades holds them: one source for the simulator and the estimators)


def flexure_freq_setting() -> Any:
    """The flexure_freq_hz field of every method with a flexure model (declared here once)."""
    return setting(FLEXURE_FREQ_HZ, "flexure natural (stiffness) frequency per body axis (2nd-order Gauss-Markov; "
                   "docs/sensor-model.md section 6)", unit="Hz", check=vector3(strict=True, hi=1e3, unit="Hz"))


def flexure_damping_setting() -> Any:
    """The flexure_damping field of every method with a flexure model."""
    return setting(FLEXURE_DAMPING, "flexure damping ratio per body axis (docs/sensor-model.md section 6)",
                   check=vector3(strict=True, hi=10.0))


def flexure_sigma_setting() -> Any:
    """The flexure_sigma_rad field of every method with a flexure model."""
    return setting(FLEXURE_SIGMA_RAD, "stationary one-sigma flexure angle per body axis (docs/sensor-model.md "
                   "section 6)", unit="rad", check=vector3(strict=True, hi=0.1, unit="rad"))


# ------------------------------------------------------------------------- differential
@dataclasses.dataclass(frozen=True)
class DifferentialSettings(RecordSettings):
    """Settings of the differential estimator (aligner.estimators.differential; its module
    docstring explains each step)."""

    METHOD: ClassVar[str] = "differential"

    misalignment_order: MisalignmentOrder = choice_setting(
        "exact", "misalignment from the two attitudes: exact log map, or 1st / 2nd order (aligner.misalignment)",
        MisalignmentOrder)
    differentiator: Differentiator = choice_setting(
        "central", "rate of the errors: central differences, or a Savitzky-Golay fit (uniform steps)", Differentiator)
    savgol_window_s: float = setting(0.21, "Savitzky-Golay window (rounded to an odd sample count >= polyorder + 2)",
                                     unit="s", check=duration())
    savgol_polyorder: int = setting(2, "Savitzky-Golay polynomial order", check=integer(1, SAVGOL_POLYORDER_MAX))
    solve: Solve = choice_setting(
        "nonlinear", "per-epoch bias solve: closed form without small-angle truncation, first-order closed form "
        "(the paper's), or CasADi's rootfinder", Solve)
    rootfinder_plugin: RootfinderPlugin = choice_setting("newton", "CasADi rootfinder plugin (solve=rootfinder)",
                                                         RootfinderPlugin)
    filter: Filter = choice_setting(
        "mean", "averaging of the per-epoch estimates: the expanding-window mean (no lag, at the Cramer-Rao "
        "bound) or the paper's first-order low-pass filter (lowpass_*)", Filter)
    lowpass_tau_s: float = setting(LOWPASS_TAU_S, "low-pass time constant, filter=lowpass (the step response is "
                                   "within 2 % after 4 tau)", unit="s", check=duration())
    lowpass_growth: float = setting(LOWPASS_GROWTH, "schedule tau_k = max(tau, growth (t_k - t_0)); 0 = the "
                                    "paper's fixed filter", check=number(0.0, LOWPASS_GROWTH_MAX))
    lowpass_init: LowpassInit = choice_setting("zero", "filter start: from zero (the paper's) or the first "
                                               "estimate", LowpassInit)
    feedback_interval_s: float | None = setting(None, "seconds between IMU corrections and slave INS "
                                                "re-initialisations, None = open loop, and where the open-loop "
                                                "slave INS runs away feedback every max(1 s, 4 IMU steps), "
                                                "which the result's feedback_note says", unit="s",
                                                check=optional(duration()))
    ins: Ins = choice_setting("batch", "slave INS: 4th-order batch (aligner.core.ins) or the C runtime's causal one "
                              "(aligner.runtime.streaming)", Ins)


@dataclasses.dataclass(frozen=True)
class DifferentialMethodSettings(DifferentialSettings):
    """What aligner.estimate(method="differential") takes: the estimator's settings and
    the backend that runs them."""

    backend: Backend = choice_setting("python", "python, or the C runtime (streaming INS, no feedback)", Backend)


# ------------------------------------------------------------------------- windowed, imu
@dataclasses.dataclass(frozen=True)
class LeastSquaresSettings(RecordSettings):
    """What the two least-squares methods (windowed, imu) share: the noise model and the
    optional unknowns."""

    grade: str | None = setting(None, "sensor grade (aligner.core.grades): the noise when no density is given",
                                check=optional(grade_name), choices=tuple(GRADES))
    vrw_mps_rts: float | list | None = setting(
        None, "accelerometer white-noise density (velocity random walk), None = the grade's or estimated",
        unit="m/s/sqrt(s)", check=WHITE_NOISE_DENSITY)
    arw_rad_rts: float | list | None = setting(
        None, "gyro white-noise density (angle random walk), None = the grade's or estimated",
        unit="rad/sqrt(s)", check=WHITE_NOISE_DENSITY)
    noise_std_acc_mps2: float | list | None = setting(
        None, "accelerometer per-sample noise std (density = std / sqrt(rate))", unit="m/s^2",
        check=optional(vector3(strict=True)))
    noise_std_gyro_radps: float | list | None = setting(
        None, "gyro per-sample noise std (density = std / sqrt(rate))", unit="rad/s",
        check=optional(vector3(strict=True)))
    estimate_misalignment: bool = setting(False, "also estimate the mounting misalignment mu", check=flag)
    estimate_lever_arm: bool = setting(False, "also estimate the lever arm (master to slave, body axes)", check=flag)
    estimate_time_offset: bool = setting(False, "also estimate the slave's time offset", check=flag)
    estimate_scale_factor: bool = setting(
        False, "also estimate the scale-factor errors: the diagonals of the axis matrices M_a, M_g "
        "(docs/sensor-model.md)", check=flag)
    estimate_axis_misalignment: bool = setting(
        False, "also estimate the axis misalignments: the off-diagonal entries of the symmetric M_a, M_g "
        "(docs/sensor-model.md)", check=flag)


# ------------------------------------------------------------------------- windowed
def _bootstrap(name, value):
    if value == "auto" or (_is_number(value) and value == 0):
        return value
    return duration()(name, value)


_bootstrap.allowed = f"auto, 0, or a number in [{DURATION_MIN_S:g}, {DURATION_MAX_S:g}]"  # type: ignore[attr-defined]  # a function attribute: the text describe() shows


@dataclasses.dataclass(frozen=True)
class WindowedSettings(LeastSquaresSettings):
    """Settings of the windowed least-squares estimator (aligner.estimators.windowed)."""

    METHOD: ClassVar[str] = "windowed"

    window: Window = choice_setting("growing", "one solve over everything (batch), an estimate every "
                                    "update_interval_s as data arrives (growing), or the last window_s (sliding)",
                                    Window)
    window_s: float = setting(10.0, "sliding window length", unit="s", check=duration())
    update_interval_s: float = setting(0.1, "time between estimates of the series (T10 is resolved to it)", unit="s",
                                       check=duration())
    max_iter: int = setting(8, "Gauss-Newton iterations at most", check=integer(1, 1000))
    bootstrap_s: Literal["auto"] | float | None = setting(
        "auto", "causal bootstrap for large biases: first span T0 (doubling), 0/None = open loop, auto = open "
        "loop unless it runs away", unit="s", check=optional(_bootstrap))
    flexure: Flexure = choice_setting(
        "none", "flexure of the slave against the master: none, or a 2nd-order Gauss-Markov angle per axis "
        "treated as a nuisance (its coloured residuals in the covariance: aligner.estimators.windowed, Flexure)", Flexure)
    flexure_freq_hz: float | list = flexure_freq_setting()
    flexure_damping: float | list = flexure_damping_setting()
    flexure_sigma_rad: float | list = flexure_sigma_setting()


# ------------------------------------------------------------------------- imu
@dataclasses.dataclass(frozen=True)
class ImuSettings(LeastSquaresSettings):
    """Settings of the direct IMU-to-IMU regression (aligner.estimators.imu_to_imu)."""

    METHOD: ClassVar[str] = "imu"

    update_interval_s: float = setting(0.1, "time between estimates of the growing-window series", unit="s",
                                       check=duration())
    max_iter: int = setting(10, "Gauss-Newton iterations at most", check=integer(1, 1000))


# ------------------------------------------------------------------------- kalman
def _measurements(name, value):
    parts = [p.strip() for p in str(value).split("+") if p.strip()] if isinstance(value, str) else []
    allowed = get_args(KalmanMeasurement)
    if not parts or any(p not in allowed for p in parts) or len(set(parts)) != len(parts):
        raise ValueError(f"{name} must be distinct names from {allowed} joined by '+', got {value!r}")
    return value


_measurements.allowed = "distinct names of velocity, attitude, position joined by '+'"  # type: ignore[attr-defined]  # a function attribute: the text describe() shows


@dataclasses.dataclass(frozen=True)
class KalmanSettings(RecordSettings):
    """Settings of the error-state Kalman filter (aligner.estimators.kalman;
    docs/methods/kalman.md explains each).

    sigma_velocity_mps, sigma_attitude_rad, sigma_position_m are the measurement noise
    (the master's error) and the initial error of the transfer; None (default): measured
    from the record (aligner.estimators.kalman.noise.measurement_noise_from_record). passes: 1, or more to
    relinearise (each pass starts the IMU correction at the previous pass's estimate);
    None = automatic: relinearising in feedforward mode (it linearises about the raw slave
    for the whole record), when the misalignment or an axis matrix is estimated, or when the
    prior gyro bias turns the slave by more than aligner.estimators.kalman.filter.LINEAR_LIMIT_RAD
    before the first feedback (MEMS), as many passes as it takes to settle
    (aligner.estimators.kalman.filter.AUTOMATIC_PASS_CHANGE_SIGMA, at most AUTOMATIC_MAX_PASSES);
    else 1.
    """

    METHOD: ClassVar[str] = "kalman"

    measurements: str = setting("velocity+attitude", "master quantities the filter measures, joined by '+'",
                                check=_measurements, choices=get_args(KalmanMeasurement))
    attitude_form: AttitudeForm = choice_setting("rotvec", "attitude measurement: rotation vector or Euler angles",
                                                 AttitudeForm)
    measurement_rate_hz: float = setting(10.0, "measurement rate (<= the slave rate)", unit="Hz",
                                         check=number(0.0, 1e5, "Hz", lo_open=True))
    mode: KalmanMode = choice_setting("feedback", "feed the estimate back into the slave INS, or not", KalmanMode)
    feedback_interval_s: float = setting(1.0, "time between feedbacks", unit="s", check=duration())
    grade: str | None = setting(None, "sensor grade (aligner.core.grades): process noise and prior sigma of the biases; "
                                "None = the noise estimated from the record (a differential first pass) and a "
                                "bias prior scaled from it", check=optional(grade_name),
                                choices=tuple(GRADES))
    arw_rad_rts: float | list | None = setting(None, "gyro white-noise density, None = the grade's or estimated",
                                               unit="rad/sqrt(s)", check=WHITE_NOISE_DENSITY)
    vrw_mps_rts: float | list | None = setting(None, "accelerometer white-noise density, None = the grade's or "
                                               "estimated", unit="m/s/sqrt(s)", check=WHITE_NOISE_DENSITY)
    rw_bias_gyro_radps_rts: float | list = setting(0.0, "gyro bias random walk, 0 = constant biases",
                                                   unit="rad/s/sqrt(s)", check=vector3(strict=False))
    rw_bias_acc_mps2_rts: float | list = setting(0.0, "accelerometer bias random walk, 0 = constant biases",
                                                 unit="m/s^2/sqrt(s)", check=vector3(strict=False))
    sigma_bias_gyro_radps: float | list | None = setting(None, "prior sigma of the gyro bias, None = the grade's "
                                                         "bias magnitude (no grade: scaled from the record)", unit="rad/s",
                                                         check=optional(vector3(strict=True)))
    sigma_bias_acc_mps2: float | list | None = setting(None, "prior sigma of the accelerometer bias, None = the "
                                                       "grade's bias magnitude (no grade: scaled from the record)",
                                                       unit="m/s^2", check=optional(vector3(strict=True)))
    estimate_misalignment: bool = setting(False, "add the mounting misalignment mu (3 states)", check=flag)
    estimate_scale_factor: bool = setting(
        False, "add the scale-factor errors: the diagonals of the axis matrices M_a, M_g (6 states; "
        "docs/sensor-model.md)", check=flag)
    estimate_axis_misalignment: bool = setting(
        False, "add the axis misalignments: the off-diagonal entries of the symmetric M_a, M_g (6 states)",
        check=flag)
    sigma_scale_factor: float = setting(
        0.03, "prior sigma of each scale-factor error M_ii (both triads): twice the widest grade's 1.5 % "
        "(consumer, uncalibrated; docs/sensor-model.md section 4)", check=number(0.0, 1.0, lo_open=True))
    sigma_axis_misalignment: float = setting(
        0.03, "prior sigma of each axis misalignment M_ij = M_ji (both triads): a few times the widest grade's "
        "10 mrad (docs/sensor-model.md section 4)", check=number(0.0, 1.0, lo_open=True))
    flexure: Flexure = choice_setting(
        "none", "the slave's flexure relative to the master: none, or a second-order Gauss-Markov angle per body "
        "axis carried as 6 nuisance states (theta, theta'; docs/sensor-model.md section 6)", Flexure)
    flexure_freq_hz: float | list = flexure_freq_setting()
    flexure_damping: float | list = flexure_damping_setting()
    flexure_sigma_rad: float | list = flexure_sigma_setting()
    sigma_misalignment_rad: float | list = setting(1e-2, "prior sigma of mu", unit="rad", check=vector3(strict=True))
    estimate_lever_arm: bool = setting(False, "add the lever arm (3 states, body axes, slave minus master point)",
                                       check=flag)
    sigma_lever_arm_m: float | list = setting(1.0, "prior sigma of the lever arm", unit="m",
                                              check=vector3(strict=False))
    sigma_velocity_mps: float | None = setting(None, "velocity measurement noise (the master's error), None = "
                                               "measured from the record", unit="m/s",
                                               check=optional(number(0.0, MAGNITUDE_MAX, "m/s", lo_open=True)))
    sigma_attitude_rad: float | None = setting(None, "attitude measurement noise and initial transfer error, None = "
                                               "measured from the record", unit="rad",
                                               check=optional(number(0.0, math.pi, "rad", lo_open=True)))
    sigma_position_m: float | None = setting(None, "position measurement noise, None = measured from the record",
                                             unit="m", check=optional(number(0.0, 1e7, "m", lo_open=True)))
    observable_ratio: float = setting(0.5, "an axis is unobservable when sigma > ratio * prior sigma",
                                      check=number(0.0, 1.0, lo_open=True))
    passes: int | None = setting(None, "passes (more relinearise), None = automatic (one, or until they settle)", check=optional(integer(1, 10)))
    backend: Backend = choice_setting("python", "python, or the C runtime (c/aligner_kf.c; the streaming INS)",
                                      Backend)
    propagation: KalmanPropagation = choice_setting(
        "step", "covariance propagation: every IMU step, or once per measurement interval by one step of its "
        "length at its mean point (fewer operations, another discrete model; not with the flexure; "
        "docs/methods/kalman.md)", KalmanPropagation)
    ins: Ins | None = setting(None, "slave INS: batch (aligner.core.ins) or the C runtime's causal streaming one; None = "
                              "batch for the Python backend, streaming for the C one", check=optional(choice(
                                  get_args(Ins))), choices=get_args(Ins))

    def validate(self) -> None:
        super().validate()
        if self.backend == "c" and self.ins == "batch":
            refuse("ins='batch'", "with backend='c' (it always runs the streaming INS)")
        if self.propagation == "update" and self.flexure != "none":
            # the flexure's time scale (1 / omega) is shorter than a measurement interval: one
            # step over the interval does not hold its coupling to the attitude (c/aligner_kf.c)
            refuse("propagation='update'", "with the flexure states (flexure='gauss-markov': its time scale is "
                   "shorter than a measurement interval; use propagation='step')")

    def measurement_list(self) -> list[str]:
        return [p.strip() for p in str(self.measurements).split("+") if p.strip()]

    #: the measurement noise where no record says it (the online filter, a record the
    #: noise pass refuses): small and positive, for an error-free simulated master
    MEASUREMENT_NOISE_FALLBACK: ClassVar[dict] = {"sigma_velocity_mps": 1e-5, "sigma_attitude_rad": 1e-9,
                                                  "sigma_position_m": 1e-3}

    def measurement_sigmas(self) -> dict:
        """{sigma_velocity_mps (m/s), sigma_attitude_rad (rad), sigma_position_m (m)}: the
        settings, MEASUREMENT_NOISE_FALLBACK for those left None (aligner.estimators.kalman measures
        them from the record before the filter runs; this is for a filter with no record)."""
        return {k: (v if getattr(self, k) is None else float(getattr(self, k)))
                for k, v in self.MEASUREMENT_NOISE_FALLBACK.items()}
