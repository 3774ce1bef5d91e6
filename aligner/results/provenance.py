"""Where a result came from: the record written under "provenance" in the result JSON.

    provenance(inputs, settings, command=None) -> {
        "aligner_version": "0.1.0", "python": "3.11.9", "time_utc": "2026-12-15T16:30:00Z",
        "inputs": [{"role": "master", "path": "...", "sha256": "...", "bytes": 123}, ...],
        "settings": {...}, "command": [...]}

A ROS 2 bag is a directory: each file in it is listed (path inside the bag, sha256).
"""
from __future__ import annotations

import datetime
import hashlib
import platform
from pathlib import Path


def sha256_file(path) -> str:
    """The hex sha256 of a file's bytes: hashlib.file_digest, which reads into one reused
    buffer (a new 1 MB bytes object per chunk costs fresh pages every read)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def input_record(role: str, path) -> list[dict]:
    """[{role, path, sha256, bytes}] for a file, or one entry per file of a directory."""
    p = Path(path)
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    return [{"role": role, "path": str(f), "sha256": sha256_file(f), "bytes": f.stat().st_size} for f in files]


def provenance(inputs: dict, settings: dict, command: list[str] | None = None) -> dict:
    """The provenance record. inputs: {role: path} (e.g. {"master": ..., "slave": ...});
    settings: every option and setting the run used; command: the argv, if from the CLI."""
    from .. import __version__

    files = []
    for role, path in inputs.items():
        if path is not None:
            files.extend(input_record(role, path))
    now = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)
    out = {"aligner_version": __version__, "python": platform.python_version(),
           "time_utc": now.isoformat().replace("+00:00", "Z"), "inputs": files, "settings": dict(settings)}
    if command is not None:
        out["command"] = list(command)
    return out
