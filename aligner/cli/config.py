"""The run configuration file (TOML): every option of `aligner estimate` and every setting.

    # run.toml
    log = "flight.ulg"          # any option, by its long name (dashes or underscores)
    against_nav = true
    method = "differential"
    out = "result.json"
    [settings]                  # settings every method shares, as --set NAME=VALUE
    max_gap_s = 0.2
    [settings.differential]     # settings of one method: applied when it runs
    lowpass_tau_s = 1.0
    [settings.kalman]           # ... and ignored when another method runs
    measurement_rate_hz = 20.0

Relative paths are taken from the configuration file's folder. An option given on the
command line wins over the file. Settings: those of [settings] apply to whichever
method runs, so each must be a setting of that method (one that is not is refused,
naming its section, with the advice to move it to [settings.METHOD]); those of
[settings.METHOD] apply when METHOD runs and override [settings]; the sections of the
other methods are checked (a misspelt method or setting is refused) and left for their
method; a --set wins over both. Every message names the file and the key with its
section ("key 'settings.kalman.mode'"), and offers the near names of a misspelt one.
"""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from ..core.errors import InputError, did_you_mean
from ..estimators.estimate import known_methods
from ..estimators.registry import settings_class

SETTINGS_TABLE = "settings"


@dataclasses.dataclass
class ConfigSettings:
    """The settings of a configuration file: `common` ([settings], for every method) and
    `per_method` ({method: its [settings.METHOD] table}); `path` for messages."""

    path: str = ""
    common: dict = dataclasses.field(default_factory=dict)
    per_method: dict = dataclasses.field(default_factory=dict)

    def for_method(self, method: str, known=None) -> dict:
        """The settings to run `method` with: [settings], then [settings.METHOD] over it.

        known: {method: its setting names} (aligner.core.settings; a method without a settings
        class is left out and takes its tables unchecked). InputError naming the file and
        the key (with its section) for a key of [settings] that is no setting of `method`
        (the advice: move it to [settings.M], M the methods that have it), and for a key of
        any [settings.M] that is no setting of M.
        """
        known = known_settings() if known is None else known
        for m, table in self.per_method.items():
            if m in known:
                for key in table:
                    if key not in known[m]:
                        raise InputError(self.path, f"{SETTINGS_TABLE}.{m}.{key}", None,
                                         f"no setting of method {m}{did_you_mean(key, known[m])}; "
                                         f"`aligner estimate --list-settings {m}` lists them", kind="key")
        names = known.get(method)
        if names is not None:
            for key in self.common:
                if key in names:
                    continue
                having = sorted(m for m, n in known.items() if key in n)
                if having:
                    where = " or ".join(f"[{SETTINGS_TABLE}.{m}]" for m in having)
                    detail = (f"not a setting of method {method}, and [{SETTINGS_TABLE}] holds the settings "
                              f"of every method: move it to {where}")
                else:
                    every = sorted({n for ns in known.values() for n in ns})
                    detail = (f"no setting of any method{did_you_mean(key, every)}; "
                              "`aligner estimate --list-settings` lists them")
                raise InputError(self.path, f"{SETTINGS_TABLE}.{key}", None, detail, kind="key")
        chosen = self.per_method.get(method, {})
        for key, value in {**self.common, **chosen}.items():
            section = f"{SETTINGS_TABLE}.{method}" if key in chosen else SETTINGS_TABLE
            _check_value(self.path, method, f"{section}.{key}", key, value)
        return {**self.common, **chosen}


def _check_value(path: str, method: str, where: str, name: str, value) -> None:
    """The setting's own check (aligner.core.settings) on one value; InputError naming the key."""
    cls = settings_class(method)
    field = next((f for f in dataclasses.fields(cls) if f.name == name), None) if cls is not None else None
    check = None if field is None else field.metadata.get("check")
    if check is not None:
        try:
            check(name, value)
        except ValueError as exc:
            raise InputError(path, where, None, str(exc), kind="key") from None


def known_settings() -> dict:
    """{method: setting names} of every method that declares a settings class."""
    classes = {m: settings_class(m) for m in known_methods()}
    return {m: set(cls.names()) for m, cls in classes.items() if cls is not None}


def _check_type(path: str, key: str, value, default, is_path: bool) -> None:
    """InputError naming the key when `value` cannot be what the command line would give:
    a path is a string, a flag true or false, an option with a number or text default a
    value of that kind; any other a string, a number or a list of them, not a table or a
    date."""
    if is_path:
        if not isinstance(value, str) or not value:
            raise InputError(path, key, None, f"must be a path (a quoted string), got {value!r}", kind="key")
        return
    if isinstance(default, bool) or isinstance(value, bool):
        if not (isinstance(default, bool) and isinstance(value, bool)):
            want = "true or false" if isinstance(default, bool) else "a value, not true or false"
            raise InputError(path, key, None, f"must be {want}, got {value!r}", kind="key")
        return
    if isinstance(default, (int, float)) and not isinstance(value, (int, float)):
        raise InputError(path, key, None, f"must be a number, got {value!r}", kind="key")
    if isinstance(default, str) and not isinstance(value, str):
        raise InputError(path, key, None, f"must be a quoted string, got {value!r}", kind="key")
    if isinstance(value, list) and all(isinstance(v, (str, int, float)) and not isinstance(v, bool) for v in value):
        return                      # a list option (set = ["NAME=VALUE", ...], origin = [lat, lon, h])
    if not isinstance(value, (str, int, float)):
        raise InputError(path, key, None, f"must be a string or a number (or a list of them), got {value!r}",
                         kind="key")


def load_config(path, options: dict, path_options=(), methods=None, parse=None) -> tuple[dict, ConfigSettings]:
    """(options, settings) from a configuration file.

    options: {option name: its default} of the command (the accepted keys); a key not
    among them is refused naming the file and key (and the near names). path_options:
    the options that are paths, resolved against the file's folder. methods: the method
    names a [settings.METHOD] section may have (default: aligner.estimators.estimate.known_methods()).
    parse: optional callable(name, value) -> the value as the command line would read it
    (its type and choices), raising ValueError with the reason; applied to every single
    value that is no path or flag.
    Returns the file's options (underscored names) and its settings (ConfigSettings).
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(p), None, None, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(str(p), None, None, f"not a text file (UTF-8): byte {exc.object[exc.start]:#04x} at "
                         f"offset {exc.start} cannot be decoded") from None
    settings = data.pop(SETTINGS_TABLE, {})
    if not isinstance(settings, dict):
        raise InputError(str(p), SETTINGS_TABLE, None, "must be a table of NAME = VALUE", kind="key")
    out = {}
    for key, value in data.items():
        name = key.replace("-", "_")
        if name not in options:
            known = sorted(options)
            near = did_you_mean(name, known)
            raise InputError(str(p), key, None, f"no option of `aligner estimate`{near}; the options: "
                             f"{', '.join(known)}, and the [{SETTINGS_TABLE}] table", kind="key")
        default = options[name]
        _check_type(str(p), key, value, default, name in path_options)
        if name in path_options:
            value = str((p.parent / value)) if not Path(value).is_absolute() else value
        elif parse is not None and not isinstance(value, (bool, list)):
            try:
                value = parse(name, value)
            except ValueError as exc:
                raise InputError(str(p), key, None, str(exc), kind="key") from None
        out[name] = value
    if methods is None:
        methods = known_methods()
    common, per_method = {}, {}
    for key, value in settings.items():
        if not isinstance(value, dict):
            common[key] = value
        elif key in methods:
            per_method[key] = dict(value)
        else:
            raise InputError(str(p), f"{SETTINGS_TABLE}.{key}", None,
                             f"a table in [{SETTINGS_TABLE}] is one method's settings, and {key!r} is no "
                             f"method{did_you_mean(key, methods)}; the methods: {', '.join(methods)}", kind="key")
    return out, ConfigSettings(str(p), common, per_method)
