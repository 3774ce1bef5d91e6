"""estimate_log: a flight log (ULog, DataFlash, ROS bag) read, screened and estimated, as `aligner estimate --log` does.

The Python API's twin of the command line on a log, so that both give one answer:

    import aligner
    res = aligner.estimate_log("flight.ulg")                         # IMU 0 against the navigation
    res = aligner.estimate_log("log.bin", slave_imu=1, master_imu=0)   # relative biases, IMU2 - IMU

The log is read by aligner.io.logs.read_log (its options as keywords: slave_imu,
master_imu, nav, gaps, stretch, attitude, slave_topic, ...; `reader` takes any of
them too), then screened (aligner.records.saturation): the samples where an IMU saturates
(beyond its range, or the log's clip counters) and the span after a crash are left out
and listed in the result's extra["left_out"] (`keep_clipped=True` keeps them). The method
is the one `aligner estimate` picks (the IMU-to-IMU method when a master IMU is given,
else the differential method) unless `method` names one; the other keywords are the
method's settings. The reader's notes go into the result: extra["ulog"],
extra["dataflash"] or extra["rosbag"], and for a ULog whose navigation had no valid
horizontal reference the accelerometer biases are marked unobservable.
"""
from __future__ import annotations

from pathlib import Path

from ..io.logs import BAG_OPTIONS, DATAFLASH_OPTIONS, ULOG_OPTIONS, is_dataflash, is_ulog, read_log
from ..records.saturation import LeftOut, detect, leave_out
from .estimate import default_method, estimate

#: read_log's keywords (the rest of estimate_log's keywords are the method's settings)
READER_OPTIONS = tuple(dict.fromkeys(("imu_samples", *ULOG_OPTIONS, *DATAFLASH_OPTIONS, *BAG_OPTIONS)))


def screen(master, slave, clips: dict | None = None, *, keep_clipped: bool = False) -> tuple:
    """(master, slave, spans): the record without its saturated and crash spans, found from
    the samples and the reader's clip counters `clips` ({"slave": ..., "master": ...}, as
    a log record's `clips`); keep_clipped: the record unchanged and no spans."""
    if keep_clipped:
        return master, slave, []
    clips = clips or {}
    spans: list[LeftOut] = detect(master, slave, clips=clips.get("slave"), master_clips=clips.get("master"))
    if spans:
        master, slave = leave_out(master, slave, spans)
    return master, slave, spans


def add_log_notes(result, path, notes: dict):
    """Put the reader's notes of the log `path` into `result` (extra["ulog"],
    extra["dataflash"] or extra["rosbag"]; a ULog's reference flags). Returns result."""
    if is_dataflash(path):
        from ..io.dataflash import result_notes

        result.extra["dataflash"] = result_notes(notes)
    elif is_ulog(path):
        from ..io.ulog import apply_reference_flags

        apply_reference_flags(result, notes)
    else:
        result.extra["rosbag"] = notes
    return result


def estimate_log(path, method: str | None = None, *, keep_clipped: bool = False, reader: dict | None = None,
                 progress=None, **options):
    """The result (aligner.results.result.EstimateResult) of `method` on the log file `path`.

    path: a ULog (.ulg), DataFlash (.bin) or ROS bag file or folder. Keywords named in
    READER_OPTIONS (and any in `reader`) go to the reader, the others to the method as its
    settings. keep_clipped: keep saturated and crash spans (by default left out and listed
    in extra["left_out"], each with its start and end in the log's time, s, and the reason).
    """
    reader = dict(reader or {})
    settings: dict = {}
    for key, value in options.items():
        (reader if key in READER_OPTIONS else settings)[key] = value
    p = Path(path)
    rec = read_log(p, **reader)
    notes = dict(rec.notes)
    master, slave, spans = screen(rec.master, rec.slave, getattr(rec, "clips", None), keep_clipped=keep_clipped)
    if method is None:
        method, _why = default_method(master)
    res = estimate(master, slave, method=method, progress=progress, **settings)
    if spans:
        res.extra["left_out"] = [sp.to_dict() for sp in spans]
    return add_log_notes(res, p, notes)
