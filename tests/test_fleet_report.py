"""The fleet report (aligner.evaluation.fleet_report, `aligner report DIR`): the rule that
names a drifting device, a page that needs no network, and the page in a real browser."""
from __future__ import annotations

import html.parser
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from aligner.cli.main import main
from aligner.core import columns as C
from aligner.evaluation import fleet as F
from aligner.evaluation.fleet_report import fleet_report, judge

DAY_S = 86400.0


def _rows(drift_sd: float = 30.0, seed: int = 3) -> list[dict]:
    """Three vehicles of one IMU each, six weekly logs; V2's last log moves acc_x by
    drift_sd log-to-log sds (sd 1e-4 m/s^2, each estimate's sigma 1e-5)."""
    rng = np.random.default_rng(seed)
    rows = []
    for v in ("V1", "V2", "V3"):
        base = rng.normal(0, 5e-3, 6)
        for j in range(6):
            b = base + rng.normal(0, 1e-4, 6)
            if v == "V2" and j == 5:
                b[0] += drift_sd * 1e-4
            row = {c: None for c in C.FLEET_COLUMNS}
            row.update(dict(zip(C.SERIES_BIAS, b.tolist())), **dict.fromkeys(C.SERIES_SIGMA, 1e-5))
            row.update({C.FLEET_LOG: f"{v}/log{j}.ulg", C.FLEET_VEHICLE: v, C.FLEET_IMU_DEVICE: "2490378",
                        C.FLEET_METHOD: "differential", C.FLEET_STATUS: "ok"},
                       **F.start_fields(1767571200 + 7 * DAY_S * j))
            rows.append(row)
    rows.append(dict({c: None for c in C.FLEET_COLUMNS}, **{C.FLEET_LOG: "V3/broken.ulg", C.FLEET_VEHICLE: "V3",
                                                            C.FLEET_STATUS: "failed",
                                                            C.FLEET_ERROR: "V3/broken.ulg: not a ULog file"}))
    return rows


def test_the_rule_names_the_device_whose_latest_log_leaves_its_history():
    rows = [r for r in _rows() if r[C.FLEET_STATUS] == "ok"]
    v2 = [r for r in rows if r[C.FLEET_VEHICLE] == "V2"]
    verdict = judge(v2[:-1], v2[-1], 3.0)
    assert [v["axis"] for v in verdict if v["leaves"]] == ["acc_x"]
    # 30 sds of the spread away, read through Student's t with 4 degrees of freedom (five
    # earlier logs): beyond 3 Gaussian sigmas, far short of 30 (the t's heavy tail)
    assert 3 < verdict[0]["z"] < 30
    v1 = [r for r in rows if r[C.FLEET_VEHICLE] == "V1"]
    assert not any(v["leaves"] for v in judge(v1[:-1], v1[-1], 3.0))
    # one earlier log is no spread to judge by
    assert all(v["z"] is None for v in judge(v2[:1], v2[-1], 3.0))


@pytest.mark.slow
def test_a_steady_device_is_named_at_the_rate_n_sigma_means():
    # steady devices with three earlier logs each: at N = 2 an axis is named with the
    # Gaussian two-sided probability 4.55 %; 1000 devices x 6 axes, expected 273 with a
    # binomial sd of 16: within 5 sd (a sample sd taken as the true one, without the t,
    # would name about 12 %, 700)
    rng = np.random.default_rng(11)
    named = 0
    for _ in range(1000):
        b = rng.normal(0, 1e-3, (4, 6))
        rows = [dict(zip(C.SERIES_BIAS, r), **dict.fromkeys(C.SERIES_SIGMA, 0.0)) for r in b.tolist()]
        named += sum(bool(v["leaves"]) for v in judge(rows[:-1], rows[-1], 2.0))
    assert abs(named - 273) < 5 * 16


@pytest.mark.slow
def test_the_page_names_the_drifting_device_at_the_top_and_fetches_nothing():
    page = fleet_report(_rows(), sigma_n=3.0)
    top = page[page.index('id="drifting"'):page.index('id="fleet-devices"')]
    assert "V2" in top and "V1" not in top and "V3" not in top and "acc_x" in top
    assert page.count("<svg") == 3
    assert "V3/broken.ulg: not a ULog file" in page
    # self-contained: no script, no linked file, no URL fetched (the SVG's xmlns are names, not fetched)
    assert "<script" not in page and "<link" not in page and "<img" not in page
    assert not re.search(r"""(src|href)\s*=\s*["'](?!#)""", page)
    assert not re.search(r"url\((?!#)", page) and "@import" not in page
    # a larger N names nobody
    assert "No device" in fleet_report(_rows(), sigma_n=1e6)


def _write_fleet(out, rows):
    for i, r in enumerate(rows):
        job = F.Job(key=f"log{i}", label=r[C.FLEET_LOG])
        F.write_record(out, job, {"status": r[C.FLEET_STATUS], "rows": [r]})
    F.write_table(out)


@pytest.mark.slow
def test_aligner_report_writes_the_page_from_the_table(tmp_path, capsys):
    _write_fleet(tmp_path, _rows())
    assert main(["report", str(tmp_path), "--sigma", "3"]) == 0
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>") and "V2" in page[:page.index('id="fleet-devices"')]
    assert main(["report", str(tmp_path / "none")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--sigma", "-1"]) == 2


class _Tables(html.parser.HTMLParser):
    """The cells of the table with id `want`, row by row, as the browser rendered them."""

    def __init__(self, want: str):
        super().__init__()
        self.want, self.inside, self.rows, self.cell = want, False, [], None

    def handle_starttag(self, tag, attrs):
        if tag == "table" and dict(attrs).get("id") == self.want:
            self.inside = True
        elif self.inside and tag == "tr":
            self.rows.append([])
        elif self.inside and tag in ("td", "th"):
            self.cell = ""

    def handle_endtag(self, tag):
        if tag == "table":
            self.inside = False
        elif self.inside and tag in ("td", "th") and self.cell is not None:
            self.rows[-1].append(self.cell.strip())
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


@pytest.mark.slow
def test_chromium_renders_the_report_without_a_console_message(tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if browser is None:
        # CI installs Debian's chromium (.ci/run): there a missing browser is a failure, not a skip
        if os.environ.get("CI"):
            pytest.fail("no chromium on PATH under CI: .ci/run installs Debian's package chromium")
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium)")
    page = tmp_path / "report.html"
    page.write_text(fleet_report(_rows(), sigma_n=3.0), encoding="utf-8")
    # no host name resolves and no background traffic: the page is read from the file alone
    # (the static test above checks it links to nothing); a fresh profile each run
    r = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
                        "--host-resolver-rules=MAP * ~NOTFOUND", "--dump-dom", page.as_uri()],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    console = [line for line in r.stderr.splitlines() if ":CONSOLE" in line]
    assert console == [], console
    parser = _Tables("fleet-devices")
    parser.feed(r.stdout)
    head, *body = parser.rows
    assert head == ["vehicle", "IMU", "logs", "latest log", "largest z", "verdict"]
    assert [row[0] for row in body] == ["V1", "V2", "V3"]
    verdict = {row[0]: row[5] for row in body}
    assert verdict == {"V1": "within", "V2": "leaves its history", "V3": "within"}
    assert all(row[2] == "6" for row in body)
