"""Data contracts: CSV column names, units and frames (docs/formulation.md section 7).

Written once here and imported everywhere else; never retype a column name.

Frames: body b is x forward, y right, z down; navigation n is local-level NED on the
WGS-84 ellipsoid; attitude is ZYX Euler (roll, pitch, yaw) with C_b^n = Rz(yaw) Ry(pitch) Rx(roll).
"""
from __future__ import annotations

TIME = "t_s"

#: master navigation solution: attitude (rad), NED velocity (m/s), geodetic position.
MASTER_ATTITUDE = ("roll_rad", "pitch_rad", "yaw_rad")
MASTER_VELOCITY = ("vn_mps", "ve_mps", "vd_mps")
MASTER_POSITION = ("lat_rad", "lon_rad", "h_m")
MASTER_NAV = (TIME,) + MASTER_ATTITUDE + MASTER_VELOCITY + MASTER_POSITION

#: IMU samples, body frame: specific force (m/s^2) and angular rate w_ib^b (rad/s).
IMU_ACCEL = ("fx_mps2", "fy_mps2", "fz_mps2")
IMU_GYRO = ("wx_radps", "wy_radps", "wz_radps")
IMU = (TIME,) + IMU_ACCEL + IMU_GYRO

#: accepted degree variants of radian columns and the factor that converts them to SI.
DEGREE_VARIANTS = {
    "roll_rad": "roll_deg",
    "pitch_rad": "pitch_deg",
    "yaw_rad": "yaw_deg",
    "lat_rad": "lat_deg",
    "lon_rad": "lon_deg",
    "wx_radps": "wx_degps",
    "wy_radps": "wy_degps",
    "wz_radps": "wz_degps",
}

#: IMU sample meanings (docs/formulation.md section 7).
INSTANT = "instant"          # the value at t_k
MEAN_PREV = "mean-prev"      # the mean over [t_{k-1}, t_k]
MEAN_NEXT = "mean-next"      # the mean over [t_k, t_{k+1}]
IMU_SAMPLES = (INSTANT, MEAN_PREV, MEAN_NEXT)

#: estimate series CSV.
SERIES_BIAS = (
    "bias_acc_x_mps2", "bias_acc_y_mps2", "bias_acc_z_mps2",
    "bias_gyro_x_radps", "bias_gyro_y_radps", "bias_gyro_z_radps",
)
SERIES = (TIME,) + SERIES_BIAS
SERIES_SIGMA = tuple("sigma_" + c for c in SERIES_BIAS)

#: result JSON keys.
RESULT_BIAS_ACC = "bias_acc_mps2"
RESULT_BIAS_GYRO = "bias_gyro_radps"
RESULT_SIGMA_ACC = "sigma_bias_acc_mps2"
RESULT_SIGMA_GYRO = "sigma_bias_gyro_radps"
RESULT_MISALIGNMENT = "misalignment_rad"
RESULT_LEVER_ARM = "lever_arm_m"
RESULT_TIME_OFFSET = "time_offset_s"
RESULT_SIGMA_MISALIGNMENT = "sigma_" + RESULT_MISALIGNMENT
RESULT_SIGMA_LEVER_ARM = "sigma_" + RESULT_LEVER_ARM
RESULT_SIGMA_TIME_OFFSET = "sigma_" + RESULT_TIME_OFFSET
#: the slave's axis matrices M (3x3, dimensionless; docs/sensor-model.md): scale-factor
#: errors on the diagonal, axis misalignments off it, symmetric gauge
RESULT_AXIS_MATRIX_ACC = "axis_matrix_acc"
RESULT_AXIS_MATRIX_GYRO = "axis_matrix_gyro"
RESULT_SIGMA_AXIS_MATRIX_ACC = "sigma_" + RESULT_AXIS_MATRIX_ACC
RESULT_SIGMA_AXIS_MATRIX_GYRO = "sigma_" + RESULT_AXIS_MATRIX_GYRO
#: the bias's mean over the record and its sigma (the values under RESULT_BIAS_* are at its end)
RESULT_BIAS_ACC_MEAN = "bias_acc_mean_mps2"
RESULT_BIAS_GYRO_MEAN = "bias_gyro_mean_radps"
RESULT_SIGMA_ACC_MEAN = "sigma_bias_acc_mean_mps2"
RESULT_SIGMA_GYRO_MEAN = "sigma_bias_gyro_mean_radps"
RESULT_BIAS_MEAN_KEYS = (RESULT_BIAS_ACC_MEAN, RESULT_SIGMA_ACC_MEAN, RESULT_BIAS_GYRO_MEAN, RESULT_SIGMA_GYRO_MEAN)
#: the bias instability found in the record (aligner.diagnostics.instability)
RESULT_BIAS_INSTABILITY = "bias_instability"
RESULT_METHOD = "method"
RESULT_SETTINGS = "settings"
RESULT_OBSERVABLE = "observable"
RESULT_EXTRA = "extra"
#: whether the result's residuals agree with the noise it assumed (aligner.diagnostics.consistency)
RESULT_CONSISTENCY = "consistency"
RESULT_SERIES = "series"
#: where the result came from: package version, inputs with sha256, settings, time of the run.
RESULT_PROVENANCE = "provenance"
#: the record's segments ({start_s, end_s, epochs, used}), the samples bridged across
#: drop-outs, and the drop-outs and gaps (aligner.estimators.segments, aligner.records.gaps)
RESULT_SEGMENTS = "segments"
RESULT_SAMPLES_BRIDGED = "samples_bridged"
RESULT_GAPS = "gaps"
RESULT_GAP_COUNTS = "gap_counts"
#: the glitches left out (aligner.records.glitches) and the samples they hold
RESULT_GLITCHES = "glitches"
RESULT_GLITCH_COUNT = "glitch_count"
#: the keys a result holds about the whole record, not one segment's estimate
RESULT_RECORD_KEYS = (RESULT_SEGMENTS, RESULT_SAMPLES_BRIDGED, RESULT_GAPS, RESULT_GAP_COUNTS, RESULT_GLITCHES,
                      RESULT_GLITCH_COUNT)

#: keys of the result's `observable` dict: per-axis booleans for each unknown.
OBSERVABLE_BIAS_ACC = "bias_acc"
OBSERVABLE_BIAS_GYRO = "bias_gyro"
OBSERVABLE_MISALIGNMENT = "misalignment"
OBSERVABLE_LEVER_ARM = "lever_arm"
OBSERVABLE_TIME_OFFSET = "time_offset"
OBSERVABLE_AXIS_MATRIX_ACC = "axis_matrix_acc"
OBSERVABLE_AXIS_MATRIX_GYRO = "axis_matrix_gyro"

#: the fleet table (DIR/fleet.csv and DIR/fleet.parquet of `aligner batch`,
#: aligner.evaluation.fleet): one row per log and IMU, in this column order.
FLEET_LOG = "log"                          # the log as the user named it (a path, or "runs.csv line 3")
FLEET_VEHICLE = "vehicle"                  # the manifest's vehicle, else the log's system id
FLEET_IMU_DEVICE = "imu_device_id"         # the log's IMU device id (empty for a CSV pair)
FLEET_IMU_LABEL = "imu"                    # the IMU as the log names it ("IMU 0"; empty for a CSV pair)
FLEET_START = "start_utc"                  # the log's start, ISO 8601 UTC (empty when the log has no clock)
FLEET_START_UNIX = "start_unix_s"          # the same as Unix seconds
FLEET_DURATION = "duration_s"              # the record's span, s
#: motion summary: RMS of the slave's |w_ib^b| (rad/s) and standard deviation of its |f_b| (m/s^2)
FLEET_MOTION = ("motion_rate_rms_radps", "motion_accel_std_mps2")
FLEET_METHOD = "method"
FLEET_BIAS_INSTABILITY = "bias_instability"    # the result's bias instability as JSON text, when it has one
FLEET_CONSISTENT = "consistent"            # the result's consistency verdict (true, false or empty)
#: per-axis observability of each bias (true / false)
FLEET_OBSERVABLE = tuple("observable_" + c.rsplit("_", 1)[0] for c in SERIES_BIAS)
FLEET_VERSION = "aligner_version"
FLEET_SETTINGS_HASH = "settings_sha256"    # sha256 of the method, settings and options the batch ran with
FLEET_INPUTS_HASH = "inputs_sha256"        # sha256 of the log's input files' bytes
FLEET_STATUS = "status"                    # "ok" or "failed"
FLEET_ERROR = "error"                      # a failed log's one-line error, as `aligner estimate` gives it
FLEET_COLUMNS = ((FLEET_LOG, FLEET_VEHICLE, FLEET_IMU_DEVICE, FLEET_IMU_LABEL, FLEET_START, FLEET_START_UNIX,
                  FLEET_DURATION) + FLEET_MOTION + (FLEET_METHOD,) + SERIES_BIAS + SERIES_SIGMA
                 + (FLEET_BIAS_INSTABILITY, FLEET_CONSISTENT) + FLEET_OBSERVABLE
                 + (FLEET_VERSION, FLEET_SETTINGS_HASH, FLEET_INPUTS_HASH, FLEET_STATUS, FLEET_ERROR))
