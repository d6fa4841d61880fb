"""Leg drives rounded onto the controller's setpoint grid, the rounding error shaped out of the band.

A servo controller takes leg setpoints at a finite resolution: the rig file's
``controller.setpoint_bits`` over the cylinder stroke (:attr:`shakerlab.rig.Rig.setpoint_step`;
4.58 um for the bundled rig's 16 bits over its 0.3 m stroke),
or the scale a CiA 408 valve states for its position objects; a backend tells it as
:attr:`~shakerlab.drivers.base.RigInterface.setpoint_step`.
Plain rounding adds an error of up to half a step at every sample, white, LSB/sqrt(12)
RMS spread evenly over 0 .. fs/2. For the small DOFs of a target with one dominant
axis that error is a visible fraction of the target; and because the rounding of a
drive changes discontinuously when the drive is corrected, every correction plays a
fresh rounding error that no iteration can take out. Measured (nominal rig with its
seal friction set to zero and no sensor noise, so that nothing else limits;
vertical-dominant 40 s target, worst DOF after 8 plays): 0.088 with the controller's
16-bit rounding, 0.046 with no rounding at all, 0.047 with the second-order shaping
below.

Error feedback (noise shaping, as in audio converters): with ``e[n]`` the rounding error
of sample ``n``, the value rounded is ``x[n] - sum_k c_k e[n-k]`` so that the played
setpoint is ``y = x + NTF(z) e`` with ``NTF = (1 - z^-1)^order``. At a frequency ``f`` the
error's amplitude is multiplied by ``|2 sin(pi f / fs)|^order``: at 40 Hz of 800 Hz by
0.31 (first order) or 0.097 (second order); towards fs/2 it grows to ``2^order`` times,
where neither the valves nor the oil column follow and no indicator looks. Every
value is an integer multiple of the step, so the controller's own rounding of it is the
identity, and ``|y - x| <= 2^(order-1)`` steps. A sample already on the grid (the rest at
home before and after the motion) is played unchanged and restarts the feedback, so a
drive that starts and ends at home still does, exactly.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["MAX_ORDER", "on_grid"]

FloatArray = NDArray[np.float64]

#: highest shaping order offered (higher orders push more error to fs/2 for little gain in band)
MAX_ORDER = 2


def _shaped_counts_py(x: np.ndarray, order: int) -> np.ndarray:  # pragma: no cover - compiled
    n, m = x.shape
    y = np.empty((n, m))
    for j in range(m):
        e1 = 0.0
        e2 = 0.0
        for i in range(n):
            r = x[i, j]
            if r == np.floor(r):
                # already on the grid (at rest at home, a held value): played as it is, and
                # the error feedback starts again, so that a drive at rest stays exactly at rest
                y[i, j] = r
                e1 = 0.0
                e2 = 0.0
                continue
            if order == 2:
                v = x[i, j] - 2.0 * e1 + e2
            elif order == 1:
                v = x[i, j] - e1
            else:
                v = x[i, j]
            q = np.floor(v + 0.5)
            e2 = e1
            e1 = q - v
            y[i, j] = q
    return y


@functools.cache
def _kernel() -> Callable[[np.ndarray, int], np.ndarray]:
    """The error-feedback loop compiled by numba (imported here: the options that name the
    order must not pull numba in)."""
    import numba

    return numba.njit(cache=True)(_shaped_counts_py)


def on_grid(legs: FloatArray, step: float | FloatArray, *, order: int = 2) -> FloatArray:
    """``legs`` (``(n, n_legs)``, m, one column per leg in time order) rounded to multiples
    of ``step`` (m; a scalar or one per leg) with the rounding error shaped by
    ``(1 - z^-1)^order`` (0: plain rounding). Returns a new ``(n, n_legs)`` array."""
    if not 0 <= order <= MAX_ORDER:
        raise ValueError(f"setpoint shaping order {order!r} must lie in 0..{MAX_ORDER}")
    steps = np.broadcast_to(np.asarray(step, dtype=np.float64), (np.shape(legs)[1],))
    if not (np.all(np.isfinite(steps)) and np.all(steps > 0)):
        raise ValueError(f"setpoint step {step!r} m must be finite and > 0")
    x = np.ascontiguousarray(np.asarray(legs, dtype=np.float64) / steps)
    return np.asarray(_kernel()(x, int(order)) * steps)
