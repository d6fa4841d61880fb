"""The regularised MIMO inverse used for drive computation (thesis eq. 7.1-7.2).

At every frequency line the ``(n_out, n_in)`` FRF matrix ``H`` is inverted through its
singular value decomposition. With channel weights ``w`` (``(n_out,)``, normally the
reciprocal of each target channel's RMS so that every channel's error counts relative
to its own level, thesis ch. 7.1.4) the drive correction minimises

    || diag(w) (H d - e) ||^2 + (alpha s_max)^2 ||d||^2

over the drives ``d``, i.e. ``d = (W H)^+ W e`` with ``W H = U S V^H`` and the
pseudo-inverse's singular values replaced by the Tikhonov filter
``s / (s^2 + (alpha s_max)^2)``; singular values below ``rcond * s_max`` are dropped
(relative truncation). Outside the replication band the inverse is zero, with an
optional raised-cosine transition so that drives do not ring in time.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import SignalError
from shakerlab.twr.frf import FRF

__all__ = ["band_window", "inverse_frf", "pseudo_inverse"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def band_window(
    frequencies: ArrayLike,
    band: tuple[float, float],
    transition: tuple[float, float] = (0.0, 0.0),
) -> FloatArray:
    """Weights ``(n_f,)``: 1 inside ``band`` (Hz), 0 outside, with raised-cosine edges.

    ``transition = (below, above)`` are the widths (Hz) of the ramps outside the band:
    the weight falls from 1 at ``band[0]`` to 0 at ``band[0] - below`` and from 1 at
    ``band[1]`` to 0 at ``band[1] + above``. Zero widths give a rectangular window.
    """
    f = np.asarray(frequencies, dtype=float)
    lo, hi = float(band[0]), float(band[1])
    if not (0.0 <= lo < hi):
        raise SignalError(f"band {band!r} must satisfy 0 <= low < high (Hz)")
    below, above = float(transition[0]), float(transition[1])
    if below < 0 or above < 0 or below > lo:
        raise SignalError(f"band transitions {transition!r} must be >= 0 and below <= {lo:g} Hz")
    w = ((f >= lo) & (f <= hi)).astype(float)
    if below > 0:
        ramp = (f < lo) & (f > lo - below)
        w[ramp] = 0.5 * (1.0 + np.cos(np.pi * (lo - f[ramp]) / below))
    if above > 0:
        ramp = (f > hi) & (f < hi + above)
        w[ramp] = 0.5 * (1.0 + np.cos(np.pi * (f[ramp] - hi) / above))
    return w


def pseudo_inverse(
    h: ArrayLike,
    *,
    rcond: float = 1e-3,
    tikhonov: float = 0.0,
    output_weights: ArrayLike | None = None,
    window: ArrayLike | None = None,
) -> ComplexArray:
    """Regularised inverse of every line's matrix: ``(n_f, n_out, n_in) -> (n_f, n_in, n_out)``.

    Args:
        h: FRF data ``(n_f, n_out, n_in)``.
        rcond: relative truncation threshold on the singular values of ``W H``
            (0 keeps all).
        tikhonov: ``alpha``, the Tikhonov parameter relative to the line's largest
            singular value (0 for none).
        output_weights: ``(n_out,)`` channel weights ``w`` (None: all 1).
        window: ``(n_f,)`` band weights multiplying the inverse (e.g. :func:`band_window`).

    Returns ``Hinv`` such that the drive correction is ``Hinv @ e`` for an error ``e``
    in output units; ``Hinv = (W H)^+_reg W``.
    """
    a = np.asarray(h, dtype=np.complex128)
    if a.ndim != 3:
        raise SignalError(f"FRF data must be (n_f, n_out, n_in), got shape {a.shape}")
    if rcond < 0 or tikhonov < 0:
        raise SignalError(f"rcond ({rcond!r}) and tikhonov ({tikhonov!r}) must be >= 0")
    n_f, n_out, n_in = a.shape
    w = np.ones(n_out) if output_weights is None else np.asarray(output_weights, dtype=float)
    if w.shape != (n_out,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise SignalError(f"output weights must be {n_out} finite positive numbers")
    wa = a * w[None, :, None]
    inv = np.empty((n_f, n_in, n_out), dtype=np.complex128)
    # A square line whose every singular value is kept, without a Tikhonov term, needs no
    # SVD: its pseudo-inverse is its inverse. ||A||_F ||A^-1||_F bounds the condition number
    # from above, so a line with the bound below 1 / rcond keeps all its singular values;
    # the others (and tall, wide or Tikhonov-regularised models) take the SVD. The result
    # is the same, in a fifth of the time or less on a measured model (it is inverted again
    # after every play).
    fast = np.zeros(n_f, dtype=bool)
    if tikhonov == 0 and n_out == n_in:
        try:
            direct = np.linalg.inv(wa)
        except np.linalg.LinAlgError:       # an exactly singular line: the SVD everywhere
            direct = None
        if direct is not None:
            bound = np.linalg.norm(wa, axis=(1, 2)) * np.linalg.norm(direct, axis=(1, 2))
            fast = np.isfinite(bound) & (rcond * bound < 1.0)
            inv[fast] = direct[fast]
    slow = ~fast
    if slow.any():
        u, s, vh = np.linalg.svd(wa[slow], full_matrices=False)
        smax = s[:, :1]
        with np.errstate(divide="ignore", invalid="ignore"):
            filt = s / (s * s + (tikhonov * smax) ** 2)
        filt = np.where((s > rcond * smax) & (s > 0), filt, 0.0)
        filt = np.where(np.isfinite(filt), filt, 0.0)
        # V diag(filt) U^H
        inv[slow] = (vh.conj().transpose(0, 2, 1) * filt[:, None, :]) @ u.conj().transpose(0, 2, 1)
    inv = inv * w[None, None, :]
    if window is not None:
        win = np.asarray(window, dtype=float)
        if win.shape != (n_f,):
            raise SignalError(f"window must have shape ({n_f},), got {win.shape}")
        inv = inv * win[:, None, None]
    return inv


def inverse_frf(
    frf: FRF,
    *,
    band: tuple[float, float] | None = None,
    transition: tuple[float, float] = (0.0, 0.0),
    rcond: float = 1e-3,
    tikhonov: float = 0.0,
    output_weights: ArrayLike | None = None,
) -> FRF:
    """The regularised inverse as an FRF from ``frf``'s outputs to its inputs (see :func:`pseudo_inverse`)."""
    win = None if band is None else band_window(frf.frequencies, band, transition)
    inv = pseudo_inverse(frf.data, rcond=rcond, tikhonov=tikhonov,
                         output_weights=output_weights, window=win)
    meta = frf.metadata
    meta.update({"inverse_of": meta.get("estimator", "FRF"), "rcond": repr(rcond),
                 "tikhonov": repr(tikhonov)})
    if band is not None:
        meta["band_hz"] = f"{band[0]:g}-{band[1]:g}"
    return FRF(inv, frf.frequencies, frf.output_names, frf.input_names,
               input_units=frf.output_units, output_units=frf.input_units, metadata=meta)
