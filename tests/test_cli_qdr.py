"""`aligner qdr` on a real flight: the JSON has section 7's keys, the DOT-to-DOT time
offset is the one docs/real-data.md reports, and bad arguments exit 2.
Data: D. Hurwitz and I. Klein, arXiv:2310.13452, 2023 (CC BY 4.0)."""
from __future__ import annotations

import json

import pytest

from aligner.cli.main import main
from aligner.io.qdr import qdr_dir

pytestmark = pytest.mark.skipif(not (qdr_dir() / "StraightLine" / "path_1").is_dir(),
                                reason=f"QDR data not found at {qdr_dir()} (set ALIGNER_QDR_DIR)")


@pytest.mark.slow
def test_imu_to_imu_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["qdr", "--flight", "StraightLine/path_1", "--master-imu", "1", "--slave-imu", "2",
                 "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    for k in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps", "method",
              "observable", "misalignment_rad", "time_offset_s", "sigma_time_offset_s", "lever_arm_m"):
        assert k in d, k
    # DOT2 is 11.8 samples (98.3 ms at 120 Hz) behind DOT1 on this flight (docs/real-data.md);
    # 1 ms is 100 of the fit's own sigmas and far below one 8.3 ms sample.
    assert abs(d["time_offset_s"] - 0.0983) < 1e-3
    assert "time offset" in capsys.readouterr().out


def test_against_nav_runs(tmp_path):
    out = tmp_path / "n.json"
    assert main(["qdr", "--flight", "StraightLine/path_2", "--slave-imu", "4", "--against-nav",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["method"] == "qdr-against-nav"


def test_bad_arguments(capsys):
    assert main(["qdr", "--flight", "no/such/flight"]) == 2
    assert "no flight folder" in capsys.readouterr().err
    assert main(["qdr", "--flight", "StraightLine/path_1", "--master-imu", "2", "--slave-imu", "2"]) == 2
