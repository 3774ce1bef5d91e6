"""The run configuration file (TOML): every option of `aligner estimate` and every setting.

    # run.toml
    log = "flight.ulg"          # any option, by its long name (dashes or underscores)
    against_nav = true
    method = "differential"
    out = "result.json"
    [settings]                  # the method's settings, as --set NAME=VALUE
    lowpass_tau_s = 1.0

Relative paths are taken from the configuration file's folder. An option given on the
command line wins over the file; a --set wins over [settings].
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import InputError

SETTINGS_TABLE = "settings"


def load_config(path, options: dict, path_options=()) -> tuple[dict, dict]:
    """(options, settings) from a configuration file.

    options: {option name: its default} of the command (the accepted keys); a key not
    among them is refused naming the file and key. path_options: the options that are
    paths, resolved against the file's folder. Returns the file's options (underscored
    names) and its [settings] table.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(p), None, None, f"not valid TOML: {exc}") from None
    settings = data.pop(SETTINGS_TABLE, {})
    if not isinstance(settings, dict):
        raise InputError(str(p), SETTINGS_TABLE, None, "must be a table of NAME = VALUE")
    out = {}
    for key, value in data.items():
        name = key.replace("-", "_")
        if name not in options:
            raise InputError(str(p), key, None, f"unknown option; known: {', '.join(sorted(options))} "
                                                f"and the [{SETTINGS_TABLE}] table")
        default = options[name]
        if isinstance(default, bool) and not isinstance(value, bool):
            raise InputError(str(p), key, None, f"must be true or false, got {value!r}")
        if name in path_options and isinstance(value, str):
            value = str((p.parent / value)) if not Path(value).is_absolute() else value
        out[name] = value
    return out, dict(settings)
