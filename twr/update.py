"""The update maths of the TWR loop on a padded record (thesis eq. 7.1, 7.2): the
line-by-line correction through the inverse (:func:`correction`, :func:`correct_drive`),
the return-to-rest pulses in the pads (:class:`ReturnToRest`, :func:`return_to_rest`),
the secant (Broyden-type) model update (:func:`secant_update`) and the model error of a
correction (:func:`prediction_error`). Pure functions of arrays;
:class:`~shakerlab.twr.iteration.Replication` applies them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
from numpy.typing import NDArray

from shakerlab.errors import ReplicationError

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


# --------------------------------------------------------------------------- module functions
def correction(
    error_spectrum: ComplexArray,
    inverse: ComplexArray,
    gain: FloatArray | float = 1.0,
) -> ComplexArray:
    """Drive correction spectrum ``H^-1 (Gain . Error)`` (eq. 7.2), line by line.

    Args:
        error_spectrum: ``(n_lines, n_resp)`` error DFT bins.
        inverse: ``(n_lines, n_drive, n_resp)`` regularised inverse.
        gain: scalar or ``(n_lines, n_resp)`` (per channel and frequency).

    Returns ``(n_lines, n_drive)``.
    """
    e = np.asarray(error_spectrum) * gain
    return np.einsum("fdr,fr->fd", inverse, e)


@dataclass(frozen=True)
class ReturnToRest:
    """Balances the low-frequency content of a desired response on a non-periodic record.

    A span of target acceleration, integrated from rest, leaves the platform with a
    velocity and an offset that it would have to hold through the whole span (the
    target's integral and first moment are not zero), and that must be undone
    somewhere. On the record's DFT such drift is a sub-band component that the inverse
    cannot realise, so it would reappear as a slow error at the span edges. Every
    desired response (the target, each error) is therefore completed in the pads,
    where errors do not count, by smooth (Hann) acceleration pulses per channel: two in
    the lead-in that set the platform moving as the span needs, two in the end pad that
    bring it home. Their amplitudes make, per channel and for the double integral of the
    desired acceleration, the velocity and position zero at the end of the record and
    zero on average over the span (the motion centred in the stroke). The completed
    response has no content left below the band, so the circular inverse realises it.

    Attributes:
        pulses: ``(4, n)`` unit pulses (lead-in, lead-in, end, end).
        weights: ``(4, n)`` linear functionals: end velocity, end position, span-mean
            velocity, span-mean position of the double integral.
        solve: ``(4, 4)`` pulse amplitudes per unit functional (negated).
    """

    pulses: FloatArray
    weights: FloatArray
    solve: FloatArray

    def functionals(self, c: FloatArray) -> FloatArray:
        """The four functionals of every channel of ``c`` ``(n, n_resp)``: ``(4, n_resp)``."""
        return self.weights @ c

    def apply(self, c: FloatArray) -> FloatArray:
        """``c`` completed by the pulses that zero its functionals, ``(n, n_resp)``."""
        alpha = -self.solve @ self.functionals(c)              # (4, n_resp)
        return c + self.pulses.T @ alpha


def return_to_rest(
    n: int, sample_rate: float, *, span: slice, lead: tuple[int, int], tail: tuple[int, int],
) -> ReturnToRest:
    """A :class:`ReturnToRest` for a record of ``n`` samples.

    Args:
        span: the target span.
        lead: sample range ``(start, stop)`` in the lead-in for two pulses.
        tail: sample range ``(start, stop)`` in the end pad for two pulses; the record is
            at rest from ``tail[1]`` on.
    """
    dt = 1.0 / sample_rate
    t = np.arange(n) * dt
    t_end = tail[1] * dt
    a, b = span.start * dt, span.stop * dt
    t_span = b - a
    lo = np.maximum(t, a)
    w = np.zeros((4, n))
    before = t < t_end
    w[0] = np.where(before, dt, 0.0)                                   # v(t_end)
    w[1] = np.where(before, (t_end - t) * dt, 0.0)                     # p(t_end)
    inside = t < b
    w[2] = np.where(inside, (b - lo) / t_span * dt, 0.0)               # mean_span v
    w[3] = np.where(inside, ((b - t) ** 2 - (lo - t) ** 2) / (2 * t_span) * dt, 0.0)  # mean_span p
    pulses = np.zeros((4, n))
    for i, (s0, s1) in enumerate((lead, tail)):
        length = (s1 - s0) // 2
        if length < 4:
            raise ReplicationError("the pads are too short for the return pulses")
        hann = np.hanning(length + 2)[1:-1]
        pulses[2 * i, s0:s0 + length] = hann
        pulses[2 * i + 1, s1 - length:s1] = hann
    phi = w @ pulses.T                                                   # (4 functionals, 4 pulses)
    return ReturnToRest(pulses=pulses, weights=w, solve=np.asarray(np.linalg.inv(phi), dtype=np.float64))


def correct_drive(
    drive: FloatArray,
    error: FloatArray,
    inverse: ComplexArray,
    lines: NDArray[np.int64],
    *,
    gain: FloatArray | float = 1.0,
    taper: FloatArray | None = None,
    rest: ReturnToRest | None = None,
) -> FloatArray:
    """``Drive + H^-1 Error Gain`` on a whole record (eq. 7.2; eq. 7.1 with a zero drive).

    Args:
        drive: ``(n, n_drive)`` current drive record.
        error: ``(n, n_resp)`` error record (desired minus response).
        inverse: ``(len(lines), n_drive, n_resp)`` inverse at the DFT bins ``lines`` of an
            ``n``-point DFT; other bins get no correction.
        gain: scalar or ``(len(lines), n_resp)``.
        taper: ``(n,)`` window multiplying the correction (ends exactly at home).
        rest: completes the error with return pulses so that the correction ends at
            home (non-periodic records).
    """
    n = drive.shape[0]
    if rest is not None:
        error = rest.apply(error)
    spec = scipy.fft.rfft(error, axis=0)
    corr = np.zeros((n // 2 + 1, drive.shape[1]), dtype=np.complex128)
    corr[lines] = correction(spec[lines], inverse, gain)
    delta = scipy.fft.irfft(corr, n, axis=0)
    if taper is not None:
        delta *= taper[:, None]
    return drive + delta


def unpredicted(h: ComplexArray, delta_drive: ComplexArray, delta_response: ComplexArray) -> ComplexArray:
    """``dR - H dD``, ``(n_lines, n_resp)``: the part of a measured change of response
    (``(n_lines, n_resp)``) that the model ``h`` (``(n_lines, n_resp, n_drive)``) did not
    predict from the change of drive (``(n_lines, n_drive)``); what the secant update
    corrects and :func:`prediction_error` measures."""
    return np.asarray(delta_response) - np.einsum("frd,fd->fr", h, np.asarray(delta_drive))


def secant_update(
    h: ComplexArray,
    delta_drive: ComplexArray,
    delta_response: ComplexArray,
    *,
    half_width: int = 12,
    regularisation: float = 0.1,
    limit: float | None = None,
) -> ComplexArray:
    """Broyden-type (secant) update of a fine-grid FRF from one change of drive and response.

    At each line the correction ``dH`` minimises, over the ``2 half_width + 1``
    neighbouring lines ``j`` (the FRF is smooth on that scale, the drive changes point
    in different directions there),
    ``sum_j |dR_j - (H_j + dH) dD_j|^2 + lambda ||dH||^2`` with ``lambda`` =
    ``regularisation`` times the mean ``|dD|^2`` of the neighbourhood: the secant
    condition ``H_new dD = dR`` in the least-squares sense; a single line
    (``half_width = 0``, ``regularisation -> 0``) is the classic rank-one Broyden update.
    Directions the drive did not change in keep their model.

    Args:
        h: ``(n_lines, n_resp, n_drive)`` current model at consecutive DFT lines.
        delta_drive: ``(n_lines, n_drive)`` change of the drive spectrum.
        delta_response: ``(n_lines, n_resp)`` change of the response spectrum.
        limit: trust region: ``dH`` is scaled down at the lines where its Frobenius norm
            exceeds ``limit`` times that of ``H`` (None: unbounded). Where the drive
            barely moved, ``dR`` is mostly the noise of two plays and the secant
            condition divides it by a vanishing ``dD``.

    Returns the updated ``(n_lines, n_resp, n_drive)`` model.
    """
    d = np.asarray(delta_drive)
    res = unpredicted(h, d, delta_response)
    a = d[:, :, None] * d.conj()[:, None, :]            # (L, nd, nd) = dD dD^H
    b = res[:, :, None] * d.conj()[:, None, :]          # (L, nr, nd) = res dD^H
    dh = pooled_solve(a, b, half_width=half_width, regularisation=regularisation)
    if limit is not None:
        size = np.linalg.norm(dh, axis=(1, 2))
        bound = limit * np.linalg.norm(h, axis=(1, 2))
        scale = np.ones_like(size)
        over = size > bound                       # only there is the update shortened
        scale[over] = bound[over] / size[over]
        dh = dh * scale[:, None, None]
    return np.asarray(h + dh)


def prediction_error(
    h: ComplexArray,
    delta_drive: ComplexArray,
    delta_response: ComplexArray,
    weights: FloatArray | None = None,
) -> FloatArray:
    """Per response channel, the part of a measured change of response that the model did not
    predict: ``||dR - H dD|| / ||dR||`` over the lines (the model error of one correction).

    0 where the model predicted the change exactly; 1 where it predicted nothing of it (or
    something orthogonal to it); above 1 where it predicted something the rig did not do.
    The measured change includes the difference of two plays' noise, so a perfect model
    still shows the noise over the change.

    Args:
        h: ``(n_lines, n_resp, n_drive)`` the model that computed the change of drive.
        delta_drive: ``(n_lines, n_drive)`` the change of the drive spectrum.
        delta_response: ``(n_lines, n_resp)`` the measured change of the response spectrum.
        weights: ``(n_lines,)`` weight of each line (the band window), or None for all alike.

    Returns ``(n_resp,)``.
    """
    miss = unpredicted(h, delta_drive, delta_response)
    w = np.ones(miss.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    num = np.sqrt(np.sum(w[:, None] * np.abs(miss) ** 2, axis=0))
    den = np.sqrt(np.sum(w[:, None] * np.abs(np.asarray(delta_response)) ** 2, axis=0))
    return np.asarray(num / np.maximum(den, np.finfo(float).tiny), dtype=np.float64)


def pooled_solve(a: ComplexArray, b: ComplexArray, *, half_width: int, regularisation: float,
                 prior: ComplexArray | None = None) -> ComplexArray:
    """The regularised local least squares of the secant update and of the re-estimation:
    ``X`` with ``X (A + lambda I) = B + lambda prior`` at each line, ``A`` and ``B`` summed
    over the ``2 half_width + 1`` neighbouring lines (:func:`moving_sum`), ``lambda`` =
    ``regularisation`` times the mean diagonal of ``A`` there (``prior`` None: 0).

    Args:
        a: ``(n_lines, n_drive, n_drive)`` drive outer products ``D D^H``.
        b: ``(n_lines, n_resp, n_drive)`` response-drive products ``R D^H``.
        prior: ``(n_lines, n_resp, n_drive)`` what ``X`` is pulled to where the drives
            did not move.
    """
    a_sum = moving_sum(a, half_width)
    b_sum = moving_sum(b, half_width)
    n_d = a_sum.shape[1]
    lam = regularisation * np.einsum("fii->f", a_sum).real / n_d
    lam = np.maximum(lam, np.finfo(float).tiny)
    rhs = b_sum if prior is None else b_sum + lam[:, None, None] * prior
    a_reg = a_sum + lam[:, None, None] * np.eye(n_d)[None]
    # X a_reg = rhs  ->  a_reg^T X^T = rhs^T
    return np.asarray(np.linalg.solve(a_reg.transpose(0, 2, 1), rhs.transpose(0, 2, 1)).transpose(0, 2, 1))


def moving_sum(a: np.ndarray, half_width: int) -> np.ndarray:
    """Sum over lines ``l - half_width .. l + half_width`` (clipped at the ends), axis 0."""
    c = np.cumsum(a, axis=0)
    c = np.concatenate([np.zeros_like(a[:1]), c], axis=0)
    n = a.shape[0]
    idx = np.arange(n)
    hi = np.minimum(idx + half_width + 1, n)
    lo = np.maximum(idx - half_width, 0)
    return c[hi] - c[lo]
