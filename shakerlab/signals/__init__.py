"""Time histories and their conditioning.

:class:`TimeHistory` is the one in-memory record type of shakerlab: float64 samples of
shape ``(n_samples, n_channels)``, a sample rate in Hz and one :class:`Channel` (name,
unit, description) per column. Conditioning functions (:func:`resample`,
:func:`detrend`, :func:`filter`, :func:`integrate`, :func:`trim`, :func:`taper`,
:func:`concatenate`) return new histories. File formats live in :mod:`shakerlab.io`.
"""

from shakerlab.signals.conditioning import (
    concatenate,
    detrend,
    filter,
    integrate,
    resample,
    taper,
    trim,
)
from shakerlab.signals.history import Channel, TimeHistory
from shakerlab.units import (
    STANDARD_GRAVITY,
    conversion_factor,
    is_known_unit,
    normalize_unit,
)

__all__ = [
    "STANDARD_GRAVITY",
    "Channel",
    "TimeHistory",
    "concatenate",
    "conversion_factor",
    "detrend",
    "filter",
    "integrate",
    "is_known_unit",
    "normalize_unit",
    "resample",
    "taper",
    "trim",
]
