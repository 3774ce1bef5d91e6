"""aligner batch (aligner.evaluation.fleet, aligner.cli.commands.batch): the manifest, the
fleet table against `aligner estimate` on each log, failures recorded, resumption."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aligner.cli.commands.batch import build_request, estimate_job
from aligner.cli.main import build_parser, main
from aligner.core import columns as C
from aligner.core.errors import InputError
from aligner.evaluation import fleet as F


def _manifest(tmp_path, text: str) -> Path:
    p = tmp_path / "runs.csv"
    p.write_text(text, encoding="utf-8")
    return p


def _touch(tmp_path, *names):
    for n in names:
        (tmp_path / n).write_text("t_s\n", encoding="utf-8")


def test_manifest_errors_name_the_manifest_column_and_line(tmp_path):
    _touch(tmp_path, "m.csv", "s.csv")
    with pytest.raises(InputError, match=r"runs.csv: column 'vehicle', line 1 \(header\): missing"):
        F.jobs_from_manifest(_manifest(tmp_path, "master,slave\nm.csv,s.csv\n"))
    with pytest.raises(InputError, match=r"column 'vehicel'.*did you mean 'vehicle'"):
        F.jobs_from_manifest(_manifest(tmp_path, "master,slave,vehicle,vehicel\nm.csv,s.csv,V1,x\n"))
    with pytest.raises(InputError, match=r"column 'slave', line 3: no such file 'nope.csv'"):
        F.jobs_from_manifest(_manifest(tmp_path, "master,slave,vehicle\nm.csv,s.csv,V1\nm.csv,nope.csv,V1\n"))
    with pytest.raises(InputError, match=r"column 'imu_samples', line 2: 'mean'.*mean-prev"):
        F.jobs_from_manifest(_manifest(tmp_path, "master,slave,vehicle,imu_samples\nm.csv,s.csv,V1,mean\n"))
    with pytest.raises(InputError, match=r"column 'vehicle', line 2: empty"):
        F.jobs_from_manifest(_manifest(tmp_path, "master,slave,vehicle\nm.csv,s.csv,\n"))
    # paths are taken from the manifest's folder, whatever the working directory
    jobs = F.jobs_from_manifest(_manifest(tmp_path, "master,slave,vehicle\nm.csv,s.csv,V1\n"))
    assert jobs[0].master == str(tmp_path / "m.csv") and jobs[0].label.endswith("runs.csv line 2")


def test_a_bad_manifest_is_exit_code_2_naming_the_line(tmp_path, capsys):
    _touch(tmp_path, "m.csv")
    man = _manifest(tmp_path, "master,slave,vehicle\nm.csv,gone.csv,V1\n")
    assert main(["batch", "--manifest", str(man), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "aligner batch: error:" in err and "line 2" in err and "gone.csv" in err


def _request(argv):
    return build_request(build_parser().parse_args(["batch", "--out", "x", *argv]))


def test_a_failed_log_carries_the_message_aligner_estimate_gives(tmp_path, capsys):
    m, s = tmp_path / "m.csv", tmp_path / "s.csv"
    m.write_text("t_s,roll_rad\n0,0\n", encoding="utf-8")
    s.write_text("t_s,fx_mps2\n0,0\n", encoding="utf-8")
    assert main(["estimate", "--master", str(m), "--slave", str(s), "--method", "differential"]) == 2
    said = capsys.readouterr().err.strip().splitlines()[-1].removeprefix("aligner estimate: error: ")
    job = F.jobs_from_manifest(_manifest(tmp_path, "master,slave,vehicle\nm.csv,s.csv,V1\n"))[0]
    rec = estimate_job(F.job_dict(job), _request(["--method", "differential"]))
    assert rec["status"] == F.STATUS_FAILED
    assert rec["rows"][0][C.FLEET_ERROR] == said and rec["rows"][0][C.FLEET_VEHICLE] == "V1"


def test_a_setting_the_method_does_not_have_is_refused_before_any_log(tmp_path):
    with pytest.raises(ValueError, match="--set lowpas_tau_s: no setting of method differential"):
        _request(["--method", "differential", "--set", "lowpas_tau_s=1"])


def test_a_log_is_skipped_only_with_the_same_bytes_settings_and_success(tmp_path):
    _touch(tmp_path, "m.csv", "s.csv")
    man = _manifest(tmp_path, "master,slave,vehicle\nm.csv,s.csv,V1\n")
    job = F.jobs_from_manifest(man)[0]
    sha = F.settings_hash(_request(["--method", "differential"]))
    assert not F.is_done(tmp_path / "out", job, sha)                  # no record yet
    F.write_record(tmp_path / "out", job, {"status": F.STATUS_OK, "rows": [], "inputs_sha256": job.inputs_sha256,
                                           "settings_sha256": sha})
    assert F.is_done(tmp_path / "out", job, sha)
    # another setting: another hash, the log runs again
    other = F.settings_hash(_request(["--method", "differential", "--set", "lowpass_tau_s=2"]))
    assert other != sha and not F.is_done(tmp_path / "out", job, other)
    # the same file names with other bytes: another input hash
    (tmp_path / "s.csv").write_text("t_s\n0\n", encoding="utf-8")
    assert not F.is_done(tmp_path / "out", F.jobs_from_manifest(man)[0], sha)
    # a failed log is tried again
    F.write_record(tmp_path / "out", job, {"status": F.STATUS_FAILED, "rows": [], "inputs_sha256": job.inputs_sha256,
                                           "settings_sha256": sha})
    assert not F.is_done(tmp_path / "out", job, sha)
    # a record cut short (not JSON) counts as missing
    F.record_path(tmp_path / "out", job).write_text('{"status": "ok", "ro', encoding="utf-8")
    assert not F.is_done(tmp_path / "out", job, sha)


def test_the_progress_line_counts_done_failed_remaining_and_throughput():
    import io

    from aligner.cli.progress import CountProgress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    log = io.StringIO()                             # a log file: a line at most every every_s, and the last
    bar = CountProgress("aligner batch", stream=log, every_s=1e9)
    bar(0, 0, 4, 2, 0.0)
    bar(1, 0, 3, 2, 30.0)
    bar(3, 1, 0, 2, 60.0)
    assert log.getvalue().splitlines() == [
        "aligner batch: 0 done, 0 failed, 4 remaining (2 skipped, already done)",
        "aligner batch: 3 done, 1 failed, 0 remaining (2 skipped, already done), 4 logs/min"]
    term = Tty()                                    # a terminal: redrawn in place, the line ended when stopped
    bar = CountProgress("aligner batch", stream=term)
    bar(1, 0, 5, 0, 20.0)
    bar(2, 1, 3, 0, 30.0)
    bar.close()
    assert term.getvalue() == ("\raligner batch: 1 done, 0 failed, 5 remaining, 3 logs/min\x1b[K"
                               "\raligner batch: 2 done, 1 failed, 3 remaining, 6 logs/min\x1b[K\n")


def _fleet(tmp_path, **kw):
    from aligner.sim.fleet import simulated_fleet

    return simulated_fleet(tmp_path / "fleet", **kw)


def _estimate_numbers(tmp_path, master, slave, i) -> dict:
    out = tmp_path / f"r{i}.json"
    assert main(["estimate", "--master", master, "--slave", slave, "--method", "differential", "--out", str(out),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    vals = d[C.RESULT_BIAS_ACC] + d[C.RESULT_BIAS_GYRO] + d[C.RESULT_SIGMA_ACC] + d[C.RESULT_SIGMA_GYRO]
    return dict(zip(C.SERIES_BIAS + C.SERIES_SIGMA, vals))


@pytest.mark.slow
def test_batch_on_a_local_cluster_of_two_workers_gives_aligner_estimates_numbers(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    import pyarrow.parquet as pq

    man = _fleet(tmp_path, vehicles=2, logs_per_vehicle=2, durations_s=(8.0, 12.0))
    (tmp_path / "fleet" / "bad_slave.csv").write_text("t_s,fx_mps2\n0,0\n", encoding="utf-8")
    with open(man, "a", encoding="utf-8") as fh:
        fh.write("V1/log01_master.csv,bad_slave.csv,V3\n")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        assert main(["batch", "--manifest", str(man), "--out", str(out), "--method", "differential",
                     "--scheduler", cluster.scheduler_address]) == 0
    rows = F.read_table(out)
    assert len(rows) == 5
    jobs = {j.label: j for j in F.jobs_from_manifest(man)}
    for i, row in enumerate(rows):
        job = jobs[row[C.FLEET_LOG]]
        if row[C.FLEET_VEHICLE] == "V3":
            assert row[C.FLEET_STATUS] == "failed" and "bad_slave.csv" in row[C.FLEET_ERROR]
            continue
        assert row[C.FLEET_STATUS] == "ok" and row[C.FLEET_METHOD] == "differential"
        want = _estimate_numbers(tmp_path, job.master, job.slave, i)
        # identical: the same steps on the same bytes, every digit kept in the CSV (repr)
        assert {c: row[c] for c in want} == want
    # the parquet holds the same table
    table = pq.read_table(out / F.FLEET_PARQUET).to_pylist()
    assert [r[C.SERIES_BIAS[0]] for r in table] == [r[C.SERIES_BIAS[0]] for r in rows]
    assert list(table[0]) == list(C.FLEET_COLUMNS)


def _table_without_paths(out) -> list[dict]:
    return F.read_table(out)


@pytest.mark.slow
def test_an_interrupted_batch_resumes_to_the_table_of_an_uninterrupted_one(tmp_path):
    man = _fleet(tmp_path, vehicles=2, logs_per_vehicle=3, durations_s=(6.0, 9.0))
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main(["batch", "--manifest", str(man), "--out", str(whole), "--method", "differential",
                 "--workers", "1", "--quiet"]) == 0
    cmd = [sys.executable, "-m", "aligner.cli.main", "batch", "--manifest", str(man), "--out", str(cut),
           "--method", "differential", "--workers", "2", "--quiet"]
    # its own process group, as a terminal's job: Ctrl-C reaches the batch and its workers
    # (with SIGINT's default action: a test run from a shell's background job inherits it
    # ignored, and Python then leaves Ctrl-C ignored)
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    logs = cut / F.LOGS_FOLDER
    t0 = time.monotonic()
    while not (logs.is_dir() and len(list(logs.glob("*.json"))) >= 2):
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() - t0 < 600, "no log finished in 10 minutes"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)              # Ctrl-C
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, err
    assert "interrupted" in err and "run the same command again" in err
    # no traceback from the pool's own thread as its workers are ended
    assert "Traceback" not in err and "Error" not in err, err
    finished = sorted(p.name for p in logs.glob("*.json"))
    assert 2 <= len(finished) < 6, "the interrupt came before the batch ended"
    assert not [p for p in cut.rglob("*") if p.name.endswith(".tmp")], "nothing half-written"
    for p in logs.glob("*.json"):
        assert json.loads(p.read_text())["status"] == "ok"
    assert not (cut / F.FLEET_CSV).exists()
    r = subprocess.run(cmd, stderr=subprocess.PIPE, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert f"{len(finished)} skipped" in r.stderr
    assert _table_without_paths(cut) == _table_without_paths(whole)
    assert (cut / F.FLEET_CSV).read_bytes() == (whole / F.FLEET_CSV).read_bytes()
    assert os.path.getsize(cut / F.FLEET_PARQUET) > 0


ARDUPILOT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ardupilot"
LOITER = ARDUPILOT / "copter_loiter_2imu_ekf2.bin"


@pytest.mark.slow
@pytest.mark.skipif(not LOITER.exists(), reason=f"the ArduPilot logs are not in {ARDUPILOT}")
def test_a_dataflash_log_gives_its_vehicle_imu_device_ids_and_start(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["batch", str(LOITER), "--all-imus", "--out", str(out), "--method", "differential", "--workers", "1",
                 "--quiet"]) == 0
    rows = F.read_table(out)
    assert [r[C.FLEET_IMU_LABEL] for r in rows] == ["IMU", "IMU2"]
    assert {r[C.FLEET_STATUS] for r in rows} == {"ok"}
    # the log's parameters: SYSID_THISMAV = 1, INS_GYR_ID = 2163722, INS_GYR2_ID = 2228490
    assert {r[C.FLEET_VEHICLE] for r in rows} == {"sysid 1"}
    assert [r[C.FLEET_IMU_DEVICE] for r in rows] == ["2163722", "2228490"]
    # its first 3D fix: GPS week 1966 (from Sunday 2017-09-10), 38980800 ms into it =
    # 10:49:40.8 GPS time, 10:49:22.8 UTC (18 leap seconds), 0.118 s after the log's first
    # TimeUS: the log starts at 10:49:22.7 UTC
    assert {r[C.FLEET_START] for r in rows} == {"2017-09-10T10:49:22Z"}
    assert abs(rows[0][C.FLEET_START_UNIX] - 1505040562.682) < 1e-3   # to the TimeUS microsecond, float-rounded
    # the primary IMU's row holds the numbers `aligner estimate --log` gives, and its record
    # the log's notes as estimate's result JSON has them (extra.dataflash)
    one = tmp_path / "one"
    assert main(["batch", str(LOITER), "--out", str(one), "--method", "differential", "--workers", "1",
                 "--quiet"]) == 0
    rec = json.loads(next((one / F.LOGS_FOLDER).glob("*.json")).read_text())
    capsys.readouterr()
    assert main(["estimate", "--log", str(LOITER), "--method", "differential", "--out", str(tmp_path / "r.json"),
                 "--quiet"]) == 0
    said = [line for line in capsys.readouterr().err.splitlines() if line.startswith("aligner estimate: used ")]
    want = json.loads((tmp_path / "r.json").read_text())
    assert rec["results"][0]["extra"]["dataflash"] == want["extra"]["dataflash"]
    row = F.read_table(one)[0]
    assert [row[c] for c in C.SERIES_BIAS] == want[C.RESULT_BIAS_ACC] + want[C.RESULT_BIAS_GYRO]
    # the span of the log used, as estimate says it, is in the record's notes
    assert len(said) == 1 and said[0] in rec["notes"], (said, rec["notes"])


@pytest.mark.skipif(not LOITER.exists(), reason=f"the ArduPilot logs are not in {ARDUPILOT}")
def test_log_meta_names_the_vehicle_and_the_start():
    """Who and when, for the fleet table: a DataFlash log's SYSID_THISMAV and its first
    GPS fix taken back to the log's start (the loiter log was flown on 2017-09-10, as its
    GPS week and milliseconds say); a PX4 log's hardware UUID (quadrotor_local_v6c.ulg has
    no GPS time: no start); a bag names neither (the manifest's vehicle column does)."""
    import datetime

    from aligner.io.log_meta import log_meta

    m = log_meta(LOITER)
    assert m["vehicle"] == "sysid 1"
    assert datetime.datetime.fromtimestamp(m["start_unix_s"], datetime.timezone.utc).date() == datetime.date(2017, 9, 10)
    v6c = ARDUPILOT.parent / "ulog" / "quadrotor_local_v6c.ulg"
    if v6c.exists():
        u = log_meta(v6c)
        assert u["vehicle"] and not u["vehicle"].startswith("sysid") and u["start_unix_s"] is None
    assert log_meta(ARDUPILOT / "no.bag") == {"vehicle": None, "start_unix_s": None}
