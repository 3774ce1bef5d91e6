"""pytest plugin: after a run, name every module of the aligner package that no test of
the run imported. Used to check that the fast tier still reaches every module:

    .venv/bin/python -m pytest -q -m "not slow" -p tier_check

It fails the session (exit status 1) when a module was left out."""
from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "aligner"


def package_modules() -> list[str]:
    """Every module of aligner/ (subpackages included) as a dotted name."""
    out = []
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def pytest_sessionfinish(session, exitstatus):
    missing = [m for m in package_modules() if m not in sys.modules]
    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    if missing:
        tr.write_line(f"tier_check: {len(missing)} aligner modules imported by no test of this run: "
                      + ", ".join(missing), red=True)
        session.exitstatus = 1
    else:
        tr.write_line(f"tier_check: all {len(package_modules())} aligner modules imported by this run", green=True)
