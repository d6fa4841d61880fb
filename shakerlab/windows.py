"""The half-cosine fade window, one definition for the signal conditioning and the drives.

A fade-in of ``k`` samples multiplies sample ``i < k`` by ``(1 - cos(pi i / k)) / 2`` (the
first sample becomes exactly 0); a fade-out is the mirror image (the last sample becomes
exactly 0); the plateau is exactly 1. Used by :func:`shakerlab.signals.taper` and by the
supervisor's ``fade="taper"`` (:func:`shakerlab.drivers.ramps.taper_window`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import SignalError

__all__ = ["half_cosine_window"]


def half_cosine_window(n: int, n_in: int, n_out: int | None = None) -> NDArray[np.float64]:
    """``(n,)`` window: a half-cosine fade-in over ``n_in`` samples, a fade-out over ``n_out``
    (default ``n_in``), ones between.

    Raises:
        SignalError: negative fades, or fades longer together than ``n``.
    """
    n_out = n_in if n_out is None else n_out
    if n_in < 0 or n_out < 0 or n_in + n_out > n:
        raise SignalError(f"fades of {n_in} + {n_out} samples do not fit {n} samples")
    w = np.ones(n)
    if n_in:
        w[:n_in] = 0.5 * (1.0 - np.cos(np.pi * np.arange(n_in) / n_in))
    if n_out:
        w[n - n_out:] = 0.5 * (1.0 - np.cos(np.pi * np.arange(n_out - 1, -1, -1) / n_out))
    return w
