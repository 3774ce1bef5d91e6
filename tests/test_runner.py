"""aligner.estimators.segments.estimate (the segment runner) and aligner.records.chunks (long CSV records a
window at a time): segments combined, skipped, reported; the series thinned; the chunked
reader against aligner.io.csv_files's loaders; the progress bars."""
from __future__ import annotations

import io as _io
import json

import numpy as np
import pytest

from aligner.core import columns as C
from aligner.core.errors import InputError
from aligner.core.settings import ImuSettings, RecordSettings
from aligner.estimators import segments
from aligner.estimators.imu_to_imu import estimate_imu
from aligner.io.csv_files import load_imu, load_master, require_duration
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.records import chunks
from aligner.results.report import format_result
from aligner.results.result import EstimateResult
from aligner.sim.simulator import simulate

SIGMA_TOLERANCE = 0.10


def imu_segment(master, slave, settings, prior, min_s: float = 0.0):
    """A test adapter: the imu regression (estimate_imu) on one segment as a
    SegmentEstimate with information diag(1 / sigma^2); min_s: refuse shorter segments
    with aligner.io.csv_files.require_duration's "too short"."""
    if min_s:
        require_duration(slave, min_s, "test adapter")
    kw = {k: v for k, v in settings.to_dict().items() if k not in RecordSettings.names()}
    r = estimate_imu(master, slave, **kw)
    x = np.r_[r.bias_acc_mps2, r.bias_gyro_radps]
    sg = np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps]
    return segments.SegmentEstimate(("bias_acc", "bias_gyro"), x, np.diag(1 / sg ** 2), np.isfinite(x), r)


@pytest.fixture(scope="module")
def record():
    return simulate(scenario="S2", duration_s=30, rate_hz=100, seed=4, grade="paper")


def _run(sim, fn=imu_segment, **settings):
    cfg = ImuSettings.from_kwargs(grade="paper", **settings)
    return segments.estimate(sim.master, sim.slave, cfg, fn, method="imu")


def _both(res):
    return np.r_[res.bias_acc_mps2, res.bias_gyro_radps], np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]


@pytest.mark.slow
def test_one_segment_record_is_that_segments_result(record):
    """30 s under segment_s = 300 s: the adapter's own result, every number and the series
    bit for bit, its details kept, plus the new keys."""
    ref = imu_segment(record.master, record.slave, ImuSettings.from_kwargs(grade="paper"), None).result
    got = _run(record)
    for a in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        np.testing.assert_array_equal(getattr(got, a), getattr(ref, a))
    assert got.series.keys() == ref.series.keys()
    for k in ref.series:
        np.testing.assert_array_equal(got.series[k], ref.series[k])
    assert got.extra == ref.extra and got.consistency == ref.consistency
    assert got.segments == [{"start_s": 0.0, "end_s": 30.0, "epochs": len(record.slave), "used": True}]
    assert got.gaps == [] and got.samples_bridged == 0
    d = json.loads(got.to_json())
    assert d[C.RESULT_SEGMENTS] == got.segments and d[C.RESULT_GAPS] == [] and d[C.RESULT_SAMPLES_BRIDGED] == 0
    back = EstimateResult.from_json(got.to_json())
    assert back.segments == got.segments and back.samples_bridged == 0
    assert format_result(got).find("record:") < 0            # one segment, no gap: no record line


@pytest.mark.slow
def test_segments_give_the_one_segment_estimate(record):
    """The 30-s record cut into 3 segments of 10 s: the combined estimate agrees with the
    one-segment estimate within its sigma, and the sigma within 10 %. Why: the biases
    enter the regression linearly with known noise, so the segments' Fisher information
    adds up to the whole record's but for the samples at the cuts (none are lost here:
    the pieces share no sample) and the derivative stencils at the pieces' ends; the
    estimates of the two differ by the noise of what the cuts change, a small fraction of
    sigma."""
    one = _run(record)
    three = _run(record, segment_s=10.0)
    x1, s1 = _both(one)
    x3, s3 = _both(three)
    assert np.all(np.abs(x3 - x1) < s1)
    assert np.all(np.abs(s3 / s1 - 1) < SIGMA_TOLERANCE)
    assert [e["epochs"] for e in three.segments] == [1000, 1000, 1001]
    assert all(e["used"] for e in three.segments)
    assert three.details is None                             # several segments: no details (memory)
    assert "per_segment" in three.extra and "combination_note" in three.extra
    assert three.extra["noise_source"] == one.extra["noise_source"]     # what they agree on, kept
    # chi-square dof add up: 6 residuals per sample, 6 unknowns per segment
    assert three.consistency["dof"] == 6 * len(record.slave) - 3 * 6
    assert "record: 3 segment(s), 3 used" in format_result(three)
    # the series: each segment's combined with the earlier ones; its last row is the
    # combination of all three (per axis: equal to the combined estimate, the
    # information being diagonal), its sigma the combined sigma
    last = np.array([three.series[c][-1] for c in C.SERIES_BIAS])
    np.testing.assert_allclose(last, x3, rtol=1e-9, atol=1e-18)
    sig_last = np.array([three.series[c][-1] for c in C.SERIES_SIGMA])
    np.testing.assert_allclose(sig_last, s3, rtol=1e-9)
    # and it never goes back to a single segment's sigma after the first segment
    t = three.series[C.TIME]
    late = t > 10.5
    assert np.all(three.series[C.SERIES_SIGMA[0]][late] < three.series[C.SERIES_SIGMA[0]][t < 10.0][-1])


@pytest.mark.slow
def test_a_segment_too_short_is_skipped_and_listed(record):
    """A slave gap of 1.5 s at 19.5 s splits the record into 0..19.5 s and 21..30 s; an
    adapter needing 10 s uses the first and skips the second (listed, used false)."""
    t = record.slave.t_s
    keep = (t < 19.5) | (t > 21.0)
    slave = record.slave.subset(keep)

    cfg = ImuSettings.from_kwargs(grade="paper")
    res = segments.estimate(record.master, slave, cfg, lambda *a: imu_segment(*a, min_s=10.0), method="imu")
    assert [e["used"] for e in res.segments] == [True, False]
    assert "too short" in res.segments[1]["reason"]
    assert len(res.gaps) == 1 and res.gaps[0]["action"] == "split" and res.gaps[0]["stream"] == "slave"
    assert "combination_note" not in res.extra                # one used segment: its own result
    assert "record: 2 segment(s), 1 used" in format_result(res)
    with pytest.raises(InputError, match="no segment of the record is long enough"):
        segments.estimate(record.master, slave, cfg, lambda *a: imu_segment(*a, min_s=25.0), method="imu")


@pytest.mark.slow
def test_progress_reaches_one(record):
    seen = []
    cfg = ImuSettings.from_kwargs(grade="paper", segment_s=10.0)
    segments.estimate(record.master, record.slave, cfg, imu_segment, method="imu", progress=seen.append)
    assert seen == sorted(seen) and len(seen) == 3 and seen[-1] == 1.0


@pytest.mark.slow
def test_series_step(record):
    """series_step_s = 1 s: the first row of every second of the series, and the last."""
    res = _run(record, segment_s=10.0, series_step_s=1.0)
    t = res.series[C.TIME]
    bins = np.floor(t[:-1] / 1.0)
    assert np.all(np.diff(bins) >= 1) and t[-1] == 30.0
    full = _run(record, segment_s=10.0)
    assert set(np.round(t, 9)) <= set(np.round(full.series[C.TIME], 9))


def test_auto_series_thinning():
    """series_step_s None: every row up to 60,000 epochs; beyond, at most 20,000 rows, the
    first of each step and the last row."""
    def series(n, t0=0.0):
        t = t0 + 0.01 * np.arange(n)
        return {C.TIME: t, **{c: t * 0 + 1 for c in C.SERIES_BIAS}}

    s = segments._Series(None)
    s.add(series(50_000))
    assert len(s.rows(50_000)[C.TIME]) == 50_000
    s = segments._Series(None)
    for k in range(4):                                       # 4 segments of 30,000 rows
        s.add(series(30_000, t0=300.0 * k))
    out = s.rows(120_000)[C.TIME]
    assert len(out) <= segments.AUTO_SERIES_ROWS and out[-1] == 300.0 * 3 + 0.01 * 29_999 and out[0] == 0.0
    assert len(out) > segments.AUTO_SERIES_ROWS // 2 - 1     # the step doubles at most once too far
    s = segments._Series(None)
    s.add(series(15_000))
    assert len(s.rows(120_000)[C.TIME]) == 15_000            # a long record's short series: all rows


# --- chunks --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def csv_pair(tmp_path_factory, record):
    """The record as CSV files, absolute Unix stamps (time origin 1.7e9 s)."""
    import dataclasses

    d = tmp_path_factory.mktemp("pair")
    origin = 1_700_000_000.0
    master = dataclasses.replace(record.master, time_origin_s=origin)
    master = dataclasses.replace(master, imu=dataclasses.replace(master.imu, time_origin_s=origin))
    slave = dataclasses.replace(record.slave, time_origin_s=origin)
    mp, sp = d / "master.csv", d / "slave.csv"
    write_master_csv(mp, master)
    write_imu_csv(sp, slave)
    return str(mp), str(sp)


def test_chunks_give_the_loaders_arrays_bit_for_bit(csv_pair, monkeypatch):
    monkeypatch.setattr(chunks, "READ_BYTES", 7_000)         # dozens of blocks
    mp, sp = csv_pair
    m, s = load_master(mp), load_imu(sp)
    rec = chunks.CsvRecord(mp, sp)
    got = list(rec.windows(10.0))
    assert [c.count for c in got] == [3, 3, 3] and s.time_origin_s == 1_700_000_000.0
    for a in ("t_s", "f_b_mps2", "w_ib_b_radps"):
        np.testing.assert_array_equal(np.concatenate([getattr(c.slave, a) for c in got]), getattr(s, a))
    assert all(c.slave.time_origin_s == s.time_origin_s == c.master.time_origin_s for c in got)
    for c in got:
        i = c.master_row - 1
        n = len(c.master.nav.t_s)
        for a in ("t_s", "rpy_rad", "v_ned_mps", "lat_rad", "lon_rad", "h_m"):
            np.testing.assert_array_equal(getattr(c.master.nav, a), getattr(m.nav, a)[i:i + n])
        np.testing.assert_array_equal(c.master.imu.f_b_mps2, m.imu.f_b_mps2[i:i + n])
        # one clock: the master at the slave's epochs, no more (no resampling needed)
        np.testing.assert_array_equal(c.master.nav.t_s, c.slave.t_s)


def test_blocks_kept_as_bytes_and_blocks_decoded_give_the_same_record(csv_pair, tmp_path, monkeypatch):
    """A block of ASCII lines stays bytes to the parser, one holding another character
    (an unused text column's 'é' here) or ending in blank lines is decoded line by line:
    a file whose blocks take both ways, the absolute time stamps split from either, reads
    as the loader reads it, and each block's lines are the file's lines."""
    monkeypatch.setattr(chunks, "READ_BYTES", 3_000)
    _, sp = csv_pair
    lines = open(sp, encoding="utf-8").read().rstrip("\n").split("\n")
    mixed = [lines[0] + ",note"] + [ln + ("," + ("é" if i % 97 == 0 else "x")) for i, ln in enumerate(lines[1:])]
    bad = tmp_path / "slave.csv"
    bad.write_text("\n".join(mixed) + "\n\n", encoding="utf-8")
    got_lines, kinds = [], set()
    reader = chunks._Lines(str(bad))
    while (got := reader.block()) is not None:
        row, block = got
        kinds.add(type(block).__name__)
        assert row == len(got_lines)
        got_lines += block.text.decode("utf-8").split("\n") if isinstance(block, chunks._Text) else block
    assert got_lines == mixed and kinds == {"_Text", "list"}
    ref = load_imu(str(bad))
    got = [c.slave for c in chunks.CsvRecord(csv_pair[0], str(bad)).windows(10.0)]
    for a in ("t_s", "f_b_mps2", "w_ib_b_radps"):
        np.testing.assert_array_equal(np.concatenate([getattr(s, a) for s in got]), getattr(ref, a))
    assert all(s.time_origin_s == ref.time_origin_s for s in got)


def test_a_master_on_its_own_clock_gets_a_margin(record, tmp_path, monkeypatch):
    """A master at 40 Hz beside the 100-Hz slave: each window's master spans the slave
    with SUPPORT_STEPS master samples beyond each end (where the file has them), the rows
    the loader gives there."""
    monkeypatch.setattr(chunks, "READ_BYTES", 5_000)
    master = chunks.master_subset(record.master, slice(None, None, 5))        # 20 Hz
    mp, sp = tmp_path / "m.csv", tmp_path / "s.csv"
    write_master_csv(mp, master)
    write_imu_csv(sp, record.slave)
    m = load_master(str(mp))
    got = list(chunks.CsvRecord(str(mp), str(sp)).windows(10.0))
    assert len(got) == 3
    for c in got:
        i = c.master_row - 1
        k0 = int(np.searchsorted(m.nav.t_s, c.slave.t_s[0], side="right")) - 1
        k1 = int(np.searchsorted(m.nav.t_s, c.slave.t_s[-1], side="left"))
        assert i == max(k0 - chunks.SUPPORT_STEPS, 0)
        n = len(c.master.nav.t_s)
        assert i + n - 1 == min(k1 + chunks.SUPPORT_STEPS, len(m.nav.t_s) - 1)
        np.testing.assert_array_equal(c.master.nav.rpy_rad, m.nav.rpy_rad[i:i + n])


@pytest.mark.slow
def test_chunked_estimate_is_the_in_memory_estimate(csv_pair, monkeypatch):
    """Same windows, same bits: the chunked record and the loaded one give one result."""
    monkeypatch.setattr(chunks, "READ_BYTES", 50_000)
    mp, sp = csv_pair
    rec = chunks.CsvRecord(mp, sp)
    cfg = ImuSettings.from_kwargs(grade="paper", segment_s=10.0)
    a = segments.estimate(rec.master, rec.slave, cfg, imu_segment, method="imu")
    b = segments.estimate(load_master(mp), load_imu(sp), cfg, imu_segment, method="imu")
    for x, y in zip(_both(a), _both(b)):
        np.testing.assert_array_equal(x, y)
    assert a.segments == b.segments and len(a.segments) == 3
    for k in b.series:
        np.testing.assert_array_equal(a.series[k], b.series[k])


def _corrupt(src, dst, line: int, column: str, text: str):
    lines = open(src).read().split("\n")
    names = lines[0].split(",")
    fields = lines[line - 1].split(",")
    fields[names.index(column)] = text
    lines[line - 1] = ",".join(fields)
    open(dst, "w").write("\n".join(lines))


@pytest.mark.parametrize("line, column, text", [
    (2345, "wy_radps", "1.2.3"),                             # not a number, deep in the file
    (2801, "fz_mps2", "nan"),                                # not finite
    (1503, "t_s", "1700000015"),                             # time repeated (line 1502's stamp)
    (2999, "wx_radps", "400"),                               # out of range (deg/s in rad/s)
])
def test_chunks_raise_the_loaders_error(csv_pair, tmp_path, monkeypatch, line, column, text):
    """A bad row deep in the file: the same message (file, column, global line) as
    aligner.io.csv_files.load_imu, whatever block it falls in."""
    _, sp = csv_pair
    bad = tmp_path / "slave.csv"
    _corrupt(sp, bad, line, column, text)
    with pytest.raises(InputError) as ref:
        load_imu(str(bad))
    assert ref.value.line == line
    for size in (3_000, 20_000, 1 << 22):
        monkeypatch.setattr(chunks, "READ_BYTES", size)
        with pytest.raises(InputError) as got:
            rec = chunks.CsvRecord(csv_pair[0], str(bad))
            list(rec.windows(10.0))
        assert str(got.value) == str(ref.value)


def test_chunks_refuse_what_the_loaders_refuse(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    header = tmp_path / "header.csv"
    header.write_text(",".join(C.IMU) + "\n\n")
    for p in (empty, header, tmp_path / "missing.csv", tmp_path):
        with pytest.raises(InputError) as ref:
            load_imu(str(p))
        with pytest.raises(InputError) as got:
            list(chunks.CsvRecord(str(p), str(p)).windows(10.0))
        assert str(got.value) == str(ref.value)


# --- progress bars ---------------------------------------------------------------------------
def test_progress_bar_waits_for_its_delay():
    from aligner.cli.progress import ProgressBar

    buf = _io.StringIO()
    bar = ProgressBar("estimate", stream=buf, delay_s=3600)
    bar(0.5)
    bar.done()
    assert buf.getvalue() == ""                              # ended before the delay: no bar
    bar = ProgressBar("estimate", stream=buf)
    bar(0.5)
    bar.done()
    assert buf.getvalue().splitlines() == ["estimate: 50%", "estimate: 100%"]


def test_simulate_bar_advances_while_writing(tmp_path, monkeypatch):
    """`aligner simulate`: the bar advances with every chunk generated and written, to
    100 %, never by more than a chunk's share at once (here 50 of 500 epochs)."""
    import aligner.cli.commands.simulate as cmd
    import aligner.sim.simulator as asim
    from aligner.cli.main import main

    seen = []

    class Bar:
        def __init__(self, label, *a, **k):
            pass

        def __call__(self, x):
            seen.append(x)

    real = asim.simulate_stream
    monkeypatch.setattr(cmd, "PROGRESS_MIN_EPOCHS", 0)
    monkeypatch.setattr(cmd, "ProgressBar", Bar)
    monkeypatch.setattr(asim, "simulate_stream", lambda **k: real(chunk_epochs=50, **k))
    assert main(["simulate", "--duration-s", "5", "--seed", "1", "--out", str(tmp_path / "o")]) == 0
    assert seen == sorted(seen) and seen[-1] == 1.0
    assert max(np.diff([0.0] + seen)) <= 50 / 500 + 1e-12 and len(seen) >= 10


def test_a_time_step_across_a_block_boundary_is_checked(csv_pair, tmp_path, monkeypatch):
    """Blocks share a line, so time going back from one block's last line to the next
    block's first is found, with the loader's message."""
    monkeypatch.setattr(chunks, "READ_BYTES", 3_000)
    _, sp = csv_pair
    lines = chunks._Lines(sp)
    starts = []
    while (got := lines.block()) is not None:
        starts.append(got[0])
    row = starts[40]                                         # a block's first line (data row)
    bad = tmp_path / "slave.csv"
    text = open(sp).read().split("\n")
    prev = text[row - 1].split(",")[0]                       # the stamp of the line before it
    _corrupt(sp, bad, row + 1, "t_s", prev)
    with pytest.raises(InputError) as ref:
        load_imu(str(bad))
    with pytest.raises(InputError) as got:
        list(chunks.CsvRecord(csv_pair[0], str(bad)).windows(10.0))
    assert str(got.value) == str(ref.value) and ref.value.line == row + 1


@pytest.mark.slow
def test_a_window_without_master_is_listed_not_fatal(csv_pair, tmp_path):
    """The master file ends at 20 s, the slave at 30 s: the last window has no master, so
    it is listed unused; the other two are estimated."""
    mp, sp = csv_pair
    short = tmp_path / "master.csv"
    short.write_text("\n".join(open(mp).read().split("\n")[:2002]) + "\n")     # t <= 20.00 s
    rec = chunks.CsvRecord(str(short), sp)
    cfg = ImuSettings.from_kwargs(grade="paper", segment_s=10.0)
    res = segments.estimate(rec.master, rec.slave, cfg, imu_segment, method="imu")
    assert [e["used"] for e in res.segments] == [True, True, False]
    assert res.segments[2]["reason"] == "no master samples over this window"


@pytest.mark.slow
def test_a_gap_across_a_window_cut_is_listed_as_in_memory(record, tmp_path):
    """A 1.5-s slave gap over the 10-s cut between two windows: the chunked record lists
    it as the in-memory one does (one slave split at 9.49 s), and both estimate."""
    t = record.slave.t_s
    slave = record.slave.subset((t < 9.495) | (t > 11.0))
    mp, sp = tmp_path / "m.csv", tmp_path / "s.csv"
    write_master_csv(mp, record.master)
    write_imu_csv(sp, slave)
    cfg = ImuSettings.from_kwargs(grade="paper", segment_s=10.0)
    rec = chunks.CsvRecord(str(mp), str(sp))
    a = segments.estimate(rec.master, rec.slave, cfg, imu_segment, method="imu")
    b = segments.estimate(load_master(str(mp)), load_imu(str(sp)), cfg, imu_segment, method="imu")
    assert a.gaps == b.gaps and len(a.gaps) == 1
    assert a.gaps[0]["action"] == "split" and a.gaps[0]["start_s"] == t[949] and a.gaps[0]["missing"] == len(t) - len(slave)
    assert all(e["used"] for e in a.segments + b.segments)
    # the windows differ (chunked: cut at 10 and 20 s; in memory: at the gap, then 11..30 s
    # in two), the estimates agree within their sigma
    xa, sa = _both(a)
    xb, sb = _both(b)
    assert np.all(np.abs(xa - xb) < sb) and np.all(np.abs(sa / sb - 1) < SIGMA_TOLERANCE)


def test_a_failed_run_ends_the_bar_line_on_a_terminal():
    from aligner.cli.progress import ProgressBar

    class Tty(_io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    bar = ProgressBar("estimate", stream=tty, width=10)
    bar(0.3)
    bar.close()
    assert tty.getvalue() == "\restimate [###.......]  30%\n"


# --- the CLI, through a method that runs on aligner.estimators.segments ------------------------------------
def estimate_segment(master, slave, settings, prior):
    """This module's method (the imu adapter), so that aligner.estimate reads CSV records a
    window at a time for it (aligner.estimators.estimate.reads_windows)."""
    return imu_segment(master, slave, settings, prior)


def estimate_runner_test(master, slave, **settings):
    return segments.estimate(master, slave, ImuSettings.from_kwargs(**settings), estimate_segment,
                             method="runner-test")


@pytest.mark.slow
def test_cli_estimate_reads_windows_and_thins_the_series(csv_pair, tmp_path, monkeypatch, capsys):
    import importlib

    est = importlib.import_module("aligner.estimators.estimate")
    from aligner.cli.main import main
    from aligner.io.csv_files import load_series

    monkeypatch.setitem(est.METHODS, "runner-test", estimate_runner_test)
    monkeypatch.setattr(chunks.CsvSource, "load", lambda self: pytest.fail("the record was read whole"))
    assert est.reads_windows(estimate_runner_test)
    mp, sp = csv_pair
    out, series = tmp_path / "r.json", tmp_path / "s.csv"
    rc = main(["estimate", "--master", mp, "--slave", sp, "--method", "runner-test", "--set", "grade=paper",
               "--set", "segment_s=10", "--series-step-s", "2", "--out", str(out), "--series", str(series),
               "--quiet"])
    o = capsys.readouterr()
    assert rc == 0 and "estimate:" not in o.err                # --quiet: no bar
    assert "record: 3 segment(s), 3 used (0.000-30.000 s); no drop-out or gap" in o.out
    d = json.loads(out.read_text())
    assert [s["epochs"] for s in d[C.RESULT_SEGMENTS]] == [1000, 1000, 1001] and d[C.RESULT_GAPS] == []
    t = load_series(str(series))[C.TIME]
    assert len(t) == 16 and t[-1] == 30.0 and np.all(np.diff(np.floor(t[:-1] / 2)) == 1)   # 0, 2, .., 28, 30


def test_chunks_read_the_layouts_the_loaders_read(csv_pair, tmp_path, monkeypatch):
    """A BOM, CRLF line ends, a trailing comma, an extra text column and blank lines at
    the end: the same arrays as load_imu, in blocks too."""
    monkeypatch.setattr(chunks, "READ_BYTES", 4_000)
    mp, sp = csv_pair
    lines = open(sp).read().rstrip("\n").split("\n")
    text = "\ufeff" + "\r\n".join([lines[0] + ",status,"] + [ln + ",ok," for ln in lines[1:]]) + "\r\n\r\n  \n"
    odd = tmp_path / "slave.csv"
    odd.write_bytes(text.encode("utf-8"))
    ref = load_imu(str(odd))
    got = list(chunks.CsvRecord(mp, str(odd)).windows(10.0))
    for a in ("t_s", "f_b_mps2", "w_ib_b_radps"):
        np.testing.assert_array_equal(np.concatenate([getattr(c.slave, a) for c in got]), getattr(ref, a))
    assert got[0].slave.time_origin_s == ref.time_origin_s == 1_700_000_000.0


@pytest.mark.parametrize("junk", [b"\xff", b"\x00"])
def test_chunks_name_a_bad_byte_as_the_loaders_do(csv_pair, tmp_path, monkeypatch, junk):
    """A byte that is not UTF-8, or a NUL, deep in the file: the loader's message (line,
    byte offset)."""
    monkeypatch.setattr(chunks, "READ_BYTES", 6_000)
    mp, sp = csv_pair
    raw = open(sp, "rb").read().split(b"\n")
    raw[2000] = raw[2000][:20] + junk + raw[2000][20:]
    bad = tmp_path / "slave.csv"
    bad.write_bytes(b"\n".join(raw))
    with pytest.raises(InputError) as ref:
        load_imu(str(bad))
    with pytest.raises(InputError) as got:
        list(chunks.CsvRecord(mp, str(bad)).windows(10.0))
    assert str(got.value) == str(ref.value) and ref.value.line == 2001


def test_a_long_record_warns_once_per_kind():
    """A plausibility warning that every window gives (the gyro scaled by 3 in S-turns:
    its rates vary 3 times the master's attitude rates) is given once for the record."""
    import dataclasses
    import warnings

    from aligner.records.plausibility import PlausibilityWarning

    sim = simulate(scenario="S4", duration_s=60, rate_hz=50, seed=2, grade="paper")
    slave = dataclasses.replace(sim.slave, w_ib_b_radps=sim.slave.w_ib_b_radps * 3.0)
    pieces = segments.cut(sim.master, slave, 20.0)
    warned: set = set()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for k, (m, s) in enumerate(pieces):
            chunks.Chunk(m, s, k, len(pieces), 1, 1).check(warned)
    mine = [w for w in caught if issubclass(w.category, PlausibilityWarning)]
    assert len(pieces) == 3 and len(mine) == 1, [str(w.message) for w in mine]


def _same_data(a, b) -> bool:
    """Two MasterData / ImuData with the same fields, arrays bit for bit."""
    import dataclasses

    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            if not _same_data(x, y):
                return False
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not (np.shape(x) == np.shape(y) and np.array_equal(np.asarray(x).view(np.uint8), np.asarray(y).view(np.uint8))):
                return False
        elif x != y:
            return False
    return True


@pytest.mark.parametrize("layout", ["plain", "crlf", "bom", "trailing blank lines", "no final line end", "blocks"])
def test_a_record_loaded_whole_is_the_loaders_record_however_it_was_read(tmp_path, monkeypatch, layout):
    # CsvRecord.load takes the first blocks when they hold the files whole (no second
    # parse), else the loaders: either way the loaders' data, bit for bit
    sim = simulate("S2", grade="tactical", duration_s=8, rate_hz=100, seed=3)
    write_master_csv(tmp_path / "m.csv", sim.master)
    write_imu_csv(tmp_path / "s.csv", sim.slave)
    for name in ("m.csv", "s.csv"):
        p = tmp_path / name
        text = p.read_bytes()
        if layout == "crlf":
            text = text.replace(b"\n", b"\r\n")
        elif layout == "bom":
            text = b"\xef\xbb\xbf" + text
        elif layout == "trailing blank lines":
            text = text + b"\n \n\n"
        elif layout == "no final line end":
            text = text.rstrip(b"\n")
        p.write_bytes(text)
    if layout == "blocks":
        monkeypatch.setattr(chunks, "READ_BYTES", 20_000)         # several blocks per file
    parsed = []
    monkeypatch.setattr(chunks, "load_master", lambda *a, **k: parsed.append("master") or load_master(*a, **k))
    monkeypatch.setattr(chunks, "load_imu", lambda *a, **k: parsed.append("slave") or load_imu(*a, **k))
    master, slave = chunks.CsvRecord(tmp_path / "m.csv", tmp_path / "s.csv").load()
    assert _same_data(master, load_master(tmp_path / "m.csv")) and _same_data(slave, load_imu(tmp_path / "s.csv"))
    again = layout in ("no final line end", "blocks")         # the first blocks do not hold the files whole
    assert parsed == (["master", "slave"] if again else []), parsed
