"""Writing the master, slave and series CSV files (17 significant digits, absolute times with every digit, atomically).

The formats are docs/formulation.md section 7, the ones aligner.io.csv_files reads back:
load_master, load_imu and load_series return the same float64 bits.
"""
from __future__ import annotations

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData
from .row_writer import RowWriter

#: rows written per chunk when a writer reports progress.
WRITE_CHUNK_ROWS = 20_000


def _write(path, cols: tuple[str, ...], data: np.ndarray, progress=None, time_origin_s: float = 0.0) -> None:
    """One header row, then the rows in FLOAT_FORMAT; progress(fraction) after each chunk.
    time_origin_s: when not 0, the first column is relative time written as absolute
    stamps (aligner.io.row_writer.format_times, the one absolute-time format of every CSV
    aligner writes). Atomic (aligner.io.output.atomic_file): a failed write leaves no
    partial file, and the error is an OutputError naming the file."""
    with RowWriter(path, cols, time_origin_s) as out:
        for c0 in range(0, len(data), WRITE_CHUNK_ROWS):
            chunk = data[c0:c0 + WRITE_CHUNK_ROWS]
            out.write(chunk[:, 0], chunk[:, 1:])
            if progress is not None:
                progress(min(1.0, (c0 + WRITE_CHUNK_ROWS) / len(data)))


def write_master_csv(path, master: MasterData, progress=None) -> None:
    """Write a master file: MASTER_NAV columns (SI, radians), then the master IMU's
    IMU_ACCEL + IMU_GYRO if present (its epochs must be the navigation epochs). Numbers
    with 17 significant digits, so load_master reads back the same float64 bits; with a
    time_origin_s the time column holds absolute stamps (aligner.io.row_writer.format_times),
    read back bit for bit.
    progress: optional callable taking the fraction written (0..1)."""
    nav = master.nav
    cols: tuple[str, ...] = C.MASTER_NAV
    parts = [nav.t_s[:, None], nav.rpy_rad, nav.v_ned_mps,
             np.column_stack([nav.lat_rad, nav.lon_rad, nav.h_m])]
    if master.imu is not None:
        if not np.array_equal(master.imu.t_s, nav.t_s):
            raise ValueError("the master IMU epochs differ from the navigation epochs; "
                             "one CSV cannot hold both (resample_master first)")
        cols = cols + C.IMU_ACCEL + C.IMU_GYRO
        parts += [master.imu.f_b_mps2, master.imu.w_ib_b_radps]
    _write(path, cols, np.column_stack(parts), progress, time_origin_s=master.time_origin_s)


def write_imu_csv(path, imu: ImuData, progress=None) -> None:
    """Write an IMU file (aligner.core.columns.IMU, SI units, 17 significant digits). The
    sample meaning is not stored in the file; pass it to load_imu. progress: optional
    callable taking the fraction written (0..1)."""
    _write(path, C.IMU, np.column_stack([imu.t_s, imu.f_b_mps2, imu.w_ib_b_radps]), progress,
           time_origin_s=imu.time_origin_s)


def write_series_csv(path, series: dict) -> None:
    """Write the estimate series: columns aligner.core.columns.SERIES (all required), then
    whichever SERIES_SIGMA columns the dict has, in that order. Values (N,) each, SI
    units as named; NaN (an estimate not yet available) is written as "nan"."""
    unknown = set(series) - set(C.SERIES) - set(C.SERIES_SIGMA)
    if unknown:
        raise ValueError(f"unknown series columns {sorted(unknown)}; allowed {C.SERIES + C.SERIES_SIGMA}")
    missing = [c for c in C.SERIES if c not in series]
    if missing:
        raise ValueError(f"series lacks {missing}")
    cols = C.SERIES + tuple(c for c in C.SERIES_SIGMA if c in series)
    arrays = [np.asarray(series[c], dtype=float) for c in cols]
    if any(a.shape != arrays[0].shape or a.ndim != 1 for a in arrays):
        raise ValueError("series columns must be 1-D arrays of one length")
    _write(path, cols, np.column_stack(arrays))
