"""truth.json: what a simulation drew or set for the slave (aligner.core.data.Truth).

Keys: bias_acc_mps2 (3,) m/s^2, bias_gyro_radps (3,) rad/s (columns.RESULT_BIAS_*), then
every parameter the simulation drew or set (aligner.sim.simulator.simulate's overrides, seed,
rate, duration), and "files": the data files written beside it.
"""
from __future__ import annotations

import json

import numpy as np

from ..core.columns import RESULT_BIAS_ACC, RESULT_BIAS_GYRO
from ..core.data import Truth
from ..core.errors import InputError
from .csv_files import read_text
from .output import write_text


def truth_dict(truth: Truth, files: dict | None = None) -> dict:
    """The truth.json content of `truth`; files: {"master": ..., "slave": ...} names."""
    out = {RESULT_BIAS_ACC: np.asarray(truth.bias_acc_mps2).tolist(),
           RESULT_BIAS_GYRO: np.asarray(truth.bias_gyro_radps).tolist()}
    out.update({k: v for k, v in truth.params.items() if k not in out})
    if files is not None:
        out["files"] = dict(files)
    return out


def save_truth(path, truth: Truth, files: dict | None = None) -> None:
    """Write truth.json (indented, no NaN, trailing newline)."""
    write_text(path, json.dumps(truth_dict(truth, files), indent=2, allow_nan=False) + "\n")


def load_truth(path) -> dict:
    """A truth.json as a dict; InputError naming the file and key if it lacks the biases."""
    p = str(path)
    try:
        d = json.loads(read_text(path, "JSON"))
    except json.JSONDecodeError as exc:
        raise InputError(p, None, None, f"not valid JSON: {exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(p, None, None, f"not a UTF-8 text (JSON) file: {exc.reason}") from None
    for key in (RESULT_BIAS_ACC, RESULT_BIAS_GYRO):
        v = d.get(key) if isinstance(d, dict) else None
        try:
            ok = v is not None and np.asarray(v, dtype=float).shape == (3,)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(p, key, None, f"truth file needs {key!r}: a list of 3 numbers")
    return d
