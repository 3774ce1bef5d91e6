"""A run's outputs appear together or not at all: a later output that fails, Ctrl-C or
SIGTERM while figures are written leave none of the run's files (and no temporary
file); an output named like a folder, or one of the run's inputs, is refused before
any work."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aligner.cli.main import main
from aligner.io import output

ALIGNER = [sys.executable, "-m", "aligner.cli.main"]


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    """S1, 5 s at 100 Hz, paper grade."""
    d = tmp_path_factory.mktemp("rec")
    assert main(["simulate", "--scenario", "S1", "--seed", "3", "--duration-s", "5", "--out", str(d), "--quiet"]) == 0
    return d


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


def _base(rec):
    return ["estimate", "--master", rec / "master.csv", "--slave", rec / "slave.csv", "--method", "differential",
            "--quiet"]


def test_a_failing_later_output_leaves_no_earlier_one(rec, tmp_path, capsys):
    if not Path("/dev/full").exists() or Path("/dev/full").is_file():
        pytest.skip("no /dev/full device")
    out = tmp_path / "result.json"
    rc, err = _run(capsys, *_base(rec), "--out", out, "--series", "/dev/full")
    assert rc == 2 and "/dev/full" in err
    assert list(tmp_path.iterdir()) == []          # neither result.json nor a temporary file


def test_interrupt_while_figures_are_written_leaves_nothing(rec, tmp_path, capsys, monkeypatch):
    from aligner.cli.commands import estimate as cmd

    def interrupted(folder, *args, **kwargs):
        (Path(folder) / "half.png").write_bytes(b"\x89PNG")   # one figure written, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(cmd, "write_figures", interrupted)
    rc, err = _run(capsys, *_base(rec), "--out", tmp_path / "r.json", "--series", tmp_path / "s.csv",
                   "--plot", tmp_path / "figs")
    assert rc == 130 and "interrupted" in err
    assert list(tmp_path.iterdir()) == []


def test_every_output_appears_when_the_run_completes(rec, tmp_path, capsys):
    rc, err = _run(capsys, *_base(rec), "--out", tmp_path / "r.json", "--series", tmp_path / "s.csv")
    assert rc == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "s.csv"]
    assert json.loads((tmp_path / "r.json").read_text())["method"] == "differential"


def test_an_output_named_as_a_folder_is_refused(rec, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, err = _run(capsys, *_base(rec), "--out", "newdir/")
    assert rc == 2 and "newdir/" in err and "folder" in err
    assert list(tmp_path.iterdir()) == []           # no file called newdir


@pytest.mark.parametrize("option", ["--out", "--series"])
def test_an_output_that_is_an_input_is_refused_even_with_force(rec, tmp_path, capsys, option):
    slave = rec / "slave.csv"
    before = slave.read_bytes()
    rc, err = _run(capsys, *_base(rec), option, slave, "--force")
    assert rc == 2 and "slave.csv" in err and "input" in err
    assert slave.read_bytes() == before


def test_stage_takes_back_what_it_moved_when_a_rename_fails(tmp_path):
    """commit() moves files one by one; when one cannot be moved, those already moved
    are removed again (all or nothing)."""
    a = tmp_path / "a.json"
    blocked = tmp_path / "b"
    with pytest.raises(output.OutputError):
        with output.staged_outputs() as stage:
            Path(stage.file(a)).write_text("a")
            Path(stage.file(blocked)).write_text("b")
            blocked.mkdir()                    # os.replace(file, existing folder) fails
    assert not a.exists() and [p.name for p in tmp_path.iterdir()] == ["b"]


@pytest.mark.slow
def test_sigterm_on_a_long_simulation_leaves_no_temporary_files(tmp_path):
    """A killed `aligner simulate` (SIGTERM) exits 130 and removes its staging folder.
    The record is an hour long, so the kill lands while it writes (about 1 s after
    the staging folder appears; the run itself takes well over 10 s)."""
    out = tmp_path / "sim"
    proc = subprocess.Popen([*ALIGNER, "simulate", "--duration-s", "3600", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()) and time.monotonic() < deadline:
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the simulation finished before the signal")
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert [p.name for p in tmp_path.iterdir()] == [], os.listdir(tmp_path)
