"""Units: one place for the engineering units of channels and the quantities of rig files.

Channel units are plain strings in an SI-style spelling (``"m/s^2"``, ``"g"``, ``"mm"``,
``"rad/s^2"``, ``"N"``, ``"Pa"``, ``"V"``). Files spell them in many ways (``"m/s2"``,
``"m/s**2"``, ``"G"``, ``"m/s²"``); :func:`normalize_unit` maps the known aliases to the
canonical spelling and leaves every other string as it is, so a channel in an unknown
unit (``"µε"``, ``"degC"``) still loads. Only a *conversion* needs to know the unit: a
request to convert from or to an unknown unit, or between units of different
quantities, raises :class:`~shakerlab.errors.SignalError`. Every conversion is a pure
scale factor (no offsets; temperatures are not converted), so
``x_to = x_from * conversion_factor(from, to)``.

Rig files write physical quantities as numbers (in the SI unit of their key) or as
strings that carry their own unit (``"90 l/min"``, ``"16 MPa"``), which must be of the
key's dimension: :func:`parse_quantity` returns the value in SI units. Its table is by
dimension, because a spelling can mean two things (``g``: gram as a mass, standard
gravity as an acceleration).
"""


from __future__ import annotations

import math
import re

from shakerlab.errors import SignalError

#: standard acceleration of gravity (CGPM 1901, ISO 80000-3), m/s^2 per g
STANDARD_GRAVITY: float = 9.80665

# canonical unit -> (quantity, factor to the quantity's SI unit)
_UNITS: dict[str, tuple[str, float]] = {
    # acceleration
    "m/s^2": ("acceleration", 1.0),
    "mm/s^2": ("acceleration", 1e-3),
    "cm/s^2": ("acceleration", 1e-2),
    "g": ("acceleration", STANDARD_GRAVITY),
    "mg": ("acceleration", 1e-3 * STANDARD_GRAVITY),
    # velocity
    "m/s": ("velocity", 1.0),
    "mm/s": ("velocity", 1e-3),
    "cm/s": ("velocity", 1e-2),
    "km/h": ("velocity", 1.0 / 3.6),
    # length
    "m": ("length", 1.0),
    "cm": ("length", 1e-2),
    "mm": ("length", 1e-3),
    "um": ("length", 1e-6),
    "in": ("length", 0.0254),
    # angle and its derivatives
    "rad": ("angle", 1.0),
    "mrad": ("angle", 1e-3),
    "deg": ("angle", math.pi / 180.0),
    "rad/s": ("angular velocity", 1.0),
    "deg/s": ("angular velocity", math.pi / 180.0),
    "rad/s^2": ("angular acceleration", 1.0),
    "deg/s^2": ("angular acceleration", math.pi / 180.0),
    # force, pressure, electric
    "N": ("force", 1.0),
    "kN": ("force", 1e3),
    "Pa": ("pressure", 1.0),
    "kPa": ("pressure", 1e3),
    "MPa": ("pressure", 1e6),
    "bar": ("pressure", 1e5),
    "V": ("voltage", 1.0),
    "mV": ("voltage", 1e-3),
    "A": ("current", 1.0),
    "mA": ("current", 1e-3),
    # time and frequency
    "s": ("time", 1.0),
    "ms": ("time", 1e-3),
    "Hz": ("frequency", 1.0),
}

# alias (as written in files) -> canonical spelling
_ALIASES: dict[str, str] = {
    "m/s2": "m/s^2",
    "m/s**2": "m/s^2",
    "m/s²": "m/s^2",
    "m/sec^2": "m/s^2",
    "m/sec2": "m/s^2",
    "m s^-2": "m/s^2",
    "m.s^-2": "m/s^2",
    "mm/s2": "mm/s^2",
    "mm/s²": "mm/s^2",
    "G": "g",
    "gn": "g",
    "mG": "mg",
    "m/sec": "m/s",
    "mm/sec": "mm/s",
    "kph": "km/h",
    "µm": "um",
    "μm": "um",
    "micron": "um",
    "degree": "deg",
    "degrees": "deg",
    "°": "deg",
    "rad/s2": "rad/s^2",
    "rad/s**2": "rad/s^2",
    "rad/s²": "rad/s^2",
    "rad/sec^2": "rad/s^2",
    "deg/s2": "deg/s^2",
    "deg/s²": "deg/s^2",
    "rad/sec": "rad/s",
    "deg/sec": "deg/s",
    "°/s": "deg/s",
    "volt": "V",
    "volts": "V",
    "newton": "N",
    "sec": "s",
}


def normalize_unit(unit: str) -> str:
    """Return the canonical spelling of ``unit`` (stripped), or ``unit`` itself if unknown."""
    text = unit.strip()
    if text in _UNITS:
        return text
    return _ALIASES.get(text, text)


def is_known_unit(unit: str) -> bool:
    """True when shakerlab knows how to convert ``unit`` (after alias normalisation)."""
    return normalize_unit(unit) in _UNITS


def known_units() -> tuple[str, ...]:
    """The canonical units shakerlab can convert between."""
    return tuple(_UNITS)


def quantity(unit: str) -> str:
    """The physical quantity of a known ``unit`` (``"acceleration"``, ``"length"``, ...).

    Raises:
        SignalError: ``unit`` is not known.
    """
    canonical = normalize_unit(unit)
    try:
        return _UNITS[canonical][0]
    except KeyError:
        raise SignalError(f"unknown unit {unit!r}; known units: {', '.join(_UNITS)}") from None


def conversion_factor(from_unit: str, to_unit: str) -> float:
    """Factor ``k`` with ``value_in_to_unit = k * value_in_from_unit``.

    Raises:
        SignalError: either unit is unknown, or they measure different quantities.
    """
    a = normalize_unit(from_unit)
    b = normalize_unit(to_unit)
    if a == b:
        return 1.0
    for u, original in ((a, from_unit), (b, to_unit)):
        if u not in _UNITS:
            raise SignalError(
                f"cannot convert {from_unit!r} to {to_unit!r}: unknown unit {original!r}"
            )
    qa, fa = _UNITS[a]
    qb, fb = _UNITS[b]
    if qa != qb:
        raise SignalError(
            f"cannot convert {from_unit!r} ({qa}) to {to_unit!r} ({qb}): different quantities"
        )
    return fa / fb


# unit of the time integral of a unit, for the quantities integrate() handles
_INTEGRAL: dict[str, str] = {
    "acceleration": "velocity",
    "velocity": "length",
    "angular acceleration": "angular velocity",
    "angular velocity": "angle",
}
_SI: dict[str, str] = {
    "velocity": "m/s",
    "length": "m",
    "angular velocity": "rad/s",
    "angle": "rad",
}


def integral_unit(unit: str) -> tuple[str, float]:
    """SI unit of the time integral of ``unit`` and the factor that brings data to it first.

    Returns ``(si_unit_of_integral, factor)`` such that integrating ``factor * x`` gives the
    integral in ``si_unit_of_integral``; e.g. ``"g" -> ("m/s", 9.80665)``,
    ``"mm/s" -> ("m", 1e-3)``.

    Raises:
        SignalError: the unit is unknown or its integral is not a quantity shakerlab names.
    """
    q = quantity(unit)
    if q not in _INTEGRAL:
        raise SignalError(f"no unit known for the time integral of {unit!r} ({q})")
    return _SI[_INTEGRAL[q]], _UNITS[normalize_unit(unit)][1]


# ------------------------------------------------------------- rig-file quantities
#: dimension name -> {unit spelling: factor to SI}
UNITS: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6},
    "mass": {"kg": 1.0, "g": 1e-3, "t": 1e3},
    "time": {"s": 1.0, "ms": 1e-3},
    "frequency": {"Hz": 1.0, "kHz": 1e3},
    "pressure": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "GPa": 1e9, "bar": 1e5},
    "flow": {"m^3/s": 1.0, "l/min": 1e-3 / 60.0, "l/s": 1e-3},
    "volume": {"m^3": 1.0, "l": 1e-3, "cm^3": 1e-6},
    "velocity": {"m/s": 1.0, "mm/s": 1e-3},
    "acceleration": {"m/s^2": 1.0, "g": STANDARD_GRAVITY},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3},
    "inertia": {"kg*m^2": 1.0, "kg m^2": 1.0},
    "stiffness": {"N/m": 1.0, "kN/m": 1e3, "N/mm": 1e3},
    "damping": {"N*s/m": 1.0, "N s/m": 1.0},
    "force": {"N": 1.0, "kN": 1e3},
    "power": {"W": 1.0, "kW": 1e3},
    "dimensionless": {"": 1.0},
    "per_length": {"1/m": 1.0},
}

SI_UNIT: dict[str, str] = {dim: next(iter(table)) for dim, table in UNITS.items()}

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


class UnitError(ValueError):
    """A quantity string has no number, an unknown unit or a unit of the wrong dimension."""


def parse_quantity(value: object, dimension: str) -> float:
    """Return ``value`` in the SI unit of ``dimension``.

    Args:
        value: a number (already SI) or a string ``"<number> <unit>"``.
        dimension: a key of :data:`UNITS`.

    Raises:
        UnitError: with a message that names the accepted units.
    """
    if isinstance(value, bool):
        raise UnitError(f"expected a number or a quantity string, got boolean {value!r}")
    if isinstance(value, int | float):
        return float(value)
    if not isinstance(value, str):
        raise UnitError(f"expected a number or a quantity string, got {type(value).__name__}")
    match = _QUANTITY.match(value)
    if not match:
        raise UnitError(f"{value!r} is not a quantity like '0.3 m'")
    number, unit = float(match.group(1)), match.group(2)
    table = UNITS[dimension]
    if unit == "":
        return number
    if unit not in table:
        known = ", ".join(repr(u) for u in table if u)
        raise UnitError(f"unit {unit!r} in {value!r} is not a {dimension} unit (use {known})")
    return number * table[unit]
