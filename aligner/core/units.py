"""Unit names and their factors to SI, written once (the column map and the log readers import them).

A value v in unit u is ``v * UNITS[quantity][u]`` in the SI unit of its quantity:
angle rad, angular rate rad/s, specific force m/s^2, velocity m/s, length m, time s.
The standard gravity g0 = 9.80665 m/s^2 (the CGPM's 1901 value, used by every IMU data
sheet that quotes g and mg) converts g, mg and ug.
"""
from __future__ import annotations

import math

#: standard gravity, m/s^2 (3rd CGPM, 1901), the g of accelerometer data sheets.
G0_MPS2 = 9.80665
#: 1 international knot = 1852 m per hour.
KNOT_MPS = 1852.0 / 3600.0
#: 1 international foot = 0.3048 m.
FOOT_M = 0.3048

_DEG = math.pi / 180.0

#: quantity -> {unit name: factor to SI}. SI unit first in each table.
UNITS: dict[str, dict[str, float]] = {
    "angle": {"rad": 1.0, "deg": _DEG, "mrad": 1e-3, "urad": 1e-6},
    "rate": {"rad/s": 1.0, "deg/s": _DEG, "deg/h": _DEG / 3600.0, "rad/h": 1.0 / 3600.0,
             "mrad/s": 1e-3, "urad/s": 1e-6},
    "accel": {"m/s^2": 1.0, "g": G0_MPS2, "mg": 1e-3 * G0_MPS2, "ug": 1e-6 * G0_MPS2,
              "ft/s^2": FOOT_M},
    "velocity": {"m/s": 1.0, "knots": KNOT_MPS, "km/h": 1000.0 / 3600.0, "ft/s": FOOT_M},
    "length": {"m": 1.0, "ft": FOOT_M, "km": 1000.0},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
}

#: accepted spellings of a unit (what users write) -> the name in UNITS.
ALIASES = {
    "m/s2": "m/s^2", "mps2": "m/s^2", "m/s/s": "m/s^2", "rad/sec": "rad/s", "radps": "rad/s",
    "deg/sec": "deg/s", "dps": "deg/s", "degps": "deg/s", "deg/hr": "deg/h", "kn": "knots",
    "knot": "knots", "kt": "knots", "kts": "knots", "mps": "m/s", "sec": "s", "µs": "us",
    "usec": "us", "msec": "ms", "nsec": "ns", "degrees": "deg", "radians": "rad",
    "µg": "ug", "µrad": "urad",
}

#: the SI unit of each quantity.
SI = {q: next(iter(table)) for q, table in UNITS.items()}


def factor(quantity: str, unit: str) -> float:
    """The factor that turns a value in `unit` into the SI unit of `quantity`.

    ValueError naming the accepted units if `unit` is not one of them.
    """
    table = UNITS[quantity]
    name = ALIASES.get(unit.strip(), unit.strip())
    try:
        return table[name]
    except KeyError:
        raise ValueError(f"unknown {quantity} unit {unit!r}; accepted: {', '.join(table)}") from None
