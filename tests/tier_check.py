"""pytest plugin: after a run, name every module of the aligner package that no test of
the run imported. Used to check that the fast tier still reaches every module:

    .venv/bin/python -m pytest -q -m "not slow" -p tier_check

It fails the session (exit status 1) when a module was left out. Under pytest-xdist the
tests run in the workers, not in the process that reports: each worker hands the
aligner modules it imported to the controller (workeroutput), which checks their union."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "aligner"


def package_modules() -> list[str]:
    """Every module of aligner/ (subpackages included) as a dotted name."""
    out = []
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


#: the aligner modules the xdist workers imported (filled on the controller)
WORKER_MODULES: set[str] = set()


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """xdist, on the controller: a worker finished; keep the modules it imported."""
    WORKER_MODULES.update(getattr(node, "workeroutput", {}).get("aligner_modules", ()))


def pytest_sessionfinish(session, exitstatus):
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:   # an xdist worker: report to the controller, which checks
        workeroutput["aligner_modules"] = sorted(m for m in sys.modules if m.split(".")[0] == "aligner")
        return
    imported = set(sys.modules) | WORKER_MODULES
    missing = [m for m in package_modules() if m not in imported]
    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    if missing:
        tr.write_line(f"tier_check: {len(missing)} aligner modules imported by no test of this run: "
                      + ", ".join(missing), red=True)
        session.exitstatus = 1
    else:
        tr.write_line(f"tier_check: all {len(package_modules())} aligner modules imported by this run", green=True)
