"""A simulated fleet on disk: CSV record pairs of several vehicles over weeks and the
manifest `aligner batch --manifest` reads (aligner.evaluation.fleet).

    manifest = simulated_fleet(folder, vehicles=4, logs_per_vehicle=6, durations_s=(20, 40),
                               drifting=("V2",), seed=1)

Vehicle v's slave IMU has its own biases (drawn once per vehicle) plus a turn-on change
from log to log (normal, sd TURN_ON_SD times the bias scale: the run-to-run repeatability
of a MEMS bias). A vehicle named in `drifting` keeps its biases for every log but the
last, whose accelerometer x bias and gyro z bias move by DRIFT_SD_FACTOR times that
spread: the IMU that has drifted. Log j of every vehicle starts on day 7 j after
START_UNIX_S (absolute stamps in t_s, so the fleet table has calendar times), scenario S1
with its heading drawn per log, the lengths cycling through durations_s.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..io.csv_writers import write_imu_csv, write_master_csv
from .simulator import simulate

#: 2026-01-05 00:00 UTC, whole seconds (the simulator's time_origin_s)
START_UNIX_S = 1767571200
DAY_S = 86400
#: the per-vehicle biases are drawn with these scales (m/s^2, rad/s: about 5 mm/s^2 and
#: 10 deg/h, a consumer MEMS unit's turn-on biases after factory calibration)
BIAS_SCALE_ACC_MPS2 = 5e-3
BIAS_SCALE_GYRO_RADPS = 5e-5
#: the log-to-log change, a fraction of the scale
TURN_ON_SD = 0.02
#: the drifting IMU's last log moves by this many log-to-log sds
DRIFT_SD_FACTOR = 25.0


def simulated_fleet(folder, vehicles: int = 4, logs_per_vehicle: int = 6, durations_s=(20.0, 40.0),
                    drifting=(), seed: int = 1, rate_hz: float = 100.0, grade: str = "paper") -> Path:
    """Write the fleet (module docstring) to `folder` (created); the manifest's path.
    Vehicles are named V1, V2, ...; files V1/log01_master.csv, V1/log01_slave.csv, ..."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    lines = []
    k = 0
    for v in range(1, vehicles + 1):
        name = f"V{v}"
        b_acc = rng.normal(0, BIAS_SCALE_ACC_MPS2, 3)
        b_gyro = rng.normal(0, BIAS_SCALE_GYRO_RADPS, 3)
        for j in range(logs_per_vehicle):
            acc = b_acc + rng.normal(0, TURN_ON_SD * BIAS_SCALE_ACC_MPS2, 3)
            gyro = b_gyro + rng.normal(0, TURN_ON_SD * BIAS_SCALE_GYRO_RADPS, 3)
            if name in drifting and j == logs_per_vehicle - 1:
                acc[0] += DRIFT_SD_FACTOR * TURN_ON_SD * BIAS_SCALE_ACC_MPS2
                gyro[2] += DRIFT_SD_FACTOR * TURN_ON_SD * BIAS_SCALE_GYRO_RADPS
            duration = float(durations_s[k % len(durations_s)])
            k += 1
            sim = simulate("S1", heading_deg=float(rng.uniform(0, 360)), grade=grade, duration_s=duration,
                           rate_hz=rate_hz, seed=int(rng.integers(1, 2**31)),
                           time_origin_s=float(START_UNIX_S + 7 * DAY_S * j + 3600 * v),
                           bias_acc_mps2=acc.tolist(), bias_gyro_radps=gyro.tolist())
            sub = folder / name
            sub.mkdir(exist_ok=True)
            m, s = sub / f"log{j + 1:02d}_master.csv", sub / f"log{j + 1:02d}_slave.csv"
            write_master_csv(m, sim.master)
            write_imu_csv(s, sim.slave)
            lines.append({"master": f"{name}/{m.name}", "slave": f"{name}/{s.name}", "vehicle": name})
    manifest = folder / "runs.csv"
    with open(manifest, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=["master", "slave", "vehicle"], lineterminator="\n")
        w.writeheader()
        w.writerows(lines)
    return manifest
