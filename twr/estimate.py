"""FRF estimation: H1 and Hv from averaged cross-spectra, the multisine estimator, coherences.

Cross-spectra (:func:`cross_spectra`) follow Welch's method exactly as
:func:`scipy.signal.csd` computes them (segments of ``nperseg`` samples starting at 0
and advancing by ``nperseg - noverlap``, each detrended by its mean, weighted by a
periodic Hann window, one-sided density scaling ``2 / (fs sum w^2)`` except at DC and
Nyquist), so the estimates can be checked against scipy line by line. Conventions,
with ``X`` the inputs' and ``Y`` the outputs' segment spectra::

    Gxx[k, i, j] = E[X_i X_j*]     (n_freq, n_in, n_in)
    Gyx[k, o, i] = E[Y_o X_i*]     (n_freq, n_out, n_in)   = scipy csd(x_i, y_o)
    Gyy[k, o, p] = E[Y_o Y_p*]     (n_freq, n_out, n_out)

* :func:`h1`: ``H1 = Gyx Gxx^-1`` (least squares with the error on the outputs);
* :func:`hv`: the total-least-squares estimate per output, from the eigenvector of
  the smallest eigenvalue of the ``(n_in+1)`` square cross-spectral matrix of
  ``[X, Y_o]`` (errors on inputs and outputs alike);
* :func:`multiple_coherence` ``Gyx_o Gxx^-1 Gxy_o / Gyy_oo`` and
  :func:`ordinary_coherence` ``|Gyx_oi|^2 / (Gxx_ii Gyy_oo)``;
* :func:`multisine`: thesis eq. 3.6, ``H = mean_periods(Y) / mean_periods(X)``,
  generalised to MIMO (per realisation of an orthogonal multisine set, ``H_r =
  Ybar_r Xbar_r^-1`` over its ``n_in`` experiments) and averaged over realisations,
  with the noise variance (from the period-to-period scatter) and the stochastic
  non-linear-distortion variance (from the realisation-to-realisation scatter minus
  the noise part) separated as in Pintelon & Schoukens, *System Identification*, ch. 4.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import get_window

from shakerlab.errors import SignalError
from shakerlab.twr.frf import FRF

__all__ = [
    "CrossSpectra",
    "cross_spectra",
    "h1",
    "h1_from_spectra",
    "hv",
    "hv_from_spectra",
    "multiple_coherence",
    "multisine",
    "ordinary_coherence",
    "period_noise",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


@dataclass(frozen=True)
class CrossSpectra:
    """Averaged one-sided cross-spectral density matrices of inputs and outputs.

    Attributes:
        frequencies: ``(n_freq,)`` Hz.
        gxx: ``(n_freq, n_in, n_in)``, input unit^2/Hz.
        gyx: ``(n_freq, n_out, n_in)``.
        gyy: ``(n_freq, n_out, n_out)``.
        n_segments: number of averaged segments.
        input_names, output_names, input_units, output_units: channel labels.
    """

    frequencies: FloatArray
    gxx: ComplexArray
    gyx: ComplexArray
    gyy: ComplexArray
    n_segments: int
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    input_units: tuple[str, ...]
    output_units: tuple[str, ...]

    def __add__(self, other: CrossSpectra) -> CrossSpectra:
        """Pool two sets of averages (segment-weighted), e.g. identification plus iteration data."""
        if not (np.array_equal(self.frequencies, other.frequencies)
                and self.input_names == other.input_names
                and self.output_names == other.output_names):
            raise SignalError("cannot pool cross-spectra of different lines or channels")
        n = self.n_segments + other.n_segments
        a, b = self.n_segments / n, other.n_segments / n
        return CrossSpectra(
            self.frequencies, a * self.gxx + b * other.gxx, a * self.gyx + b * other.gyx,
            a * self.gyy + b * other.gyy, n, self.input_names, self.output_names,
            self.input_units, self.output_units,
        )


def _as_array(x: ArrayLike, what: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise SignalError(f"{what} must be (n_samples, n_channels), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SignalError(f"{what} contains NaN or inf")
    return a


def _labels(obj: object, n: int, prefix: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    names = getattr(obj, "names", None)
    units = getattr(obj, "units", None)
    if names is None:
        return tuple(f"{prefix}{i + 1}" for i in range(n)), ("",) * n
    return tuple(names), tuple(units) if units is not None else ("",) * n


def _data(obj: Any) -> ArrayLike:
    if isinstance(obj, np.ndarray):
        return obj
    return obj.data if hasattr(obj, "names") else obj  # TimeHistory, else array-like


def cross_spectra(
    inputs: object,
    outputs: object,
    sample_rate: float | None = None,
    *,
    nperseg: int = 4096,
    noverlap: int | None = None,
    window: str = "hann",
    detrend: bool = True,
) -> CrossSpectra:
    """Welch cross-spectra of ``inputs`` ``(n, n_in)`` and ``outputs`` ``(n, n_out)``.

    Args:
        inputs, outputs: :class:`~shakerlab.signals.TimeHistory` or arrays of equal length.
        sample_rate: Hz; taken from the histories when omitted.
        nperseg: segment length (samples); also the line spacing ``fs / nperseg``.
        noverlap: overlap in samples (default ``nperseg // 2``).
        window: a :func:`scipy.signal.get_window` name (periodic).
        detrend: subtract each segment's mean (scipy's ``detrend="constant"``).

    Raises:
        SignalError: lengths that differ, fewer samples than one segment, or a bad overlap.
    """
    fs = sample_rate if sample_rate is not None else getattr(inputs, "sample_rate", None)
    if fs is None:
        raise SignalError("cross_spectra needs a sample rate for plain arrays")
    x = _as_array(_data(inputs), "inputs")
    y = _as_array(_data(outputs), "outputs")
    if x.shape[0] != y.shape[0]:
        raise SignalError(f"inputs have {x.shape[0]} samples, outputs {y.shape[0]}")
    nperseg = int(nperseg)
    noverlap = nperseg // 2 if noverlap is None else int(noverlap)
    if not 0 <= noverlap < nperseg:
        raise SignalError(f"noverlap {noverlap} must lie in 0..nperseg-1 ({nperseg - 1})")
    if x.shape[0] < nperseg:
        raise SignalError(f"{x.shape[0]} samples are fewer than one segment of {nperseg}")
    n_in = x.shape[1]
    z = np.hstack([x, y])
    step = nperseg - noverlap
    n_seg = (z.shape[0] - noverlap) // step
    segs = np.lib.stride_tricks.sliding_window_view(z, nperseg, axis=0)[::step][:n_seg]
    # segs: (n_seg, n_chan, nperseg)
    if detrend:
        segs = segs - segs.mean(axis=-1, keepdims=True)
    win = get_window(window, nperseg)
    spec = np.fft.rfft(segs * win, axis=-1)                  # (n_seg, n_chan, n_freq)
    spec_t = np.ascontiguousarray(spec.transpose(2, 1, 0))   # (n_freq, n_chan, n_seg)
    g = spec_t @ spec_t.conj().transpose(0, 2, 1)            # E[Z_a Z_b*] * n_seg
    scale = np.full(spec_t.shape[0], 2.0 / (fs * np.sum(win * win) * n_seg))
    scale[0] /= 2.0
    if nperseg % 2 == 0:
        scale[-1] /= 2.0
    g *= scale[:, None, None]
    in_names, in_units = _labels(inputs, n_in, "in")
    out_names, out_units = _labels(outputs, y.shape[1], "out")
    return CrossSpectra(
        frequencies=np.asarray(np.fft.rfftfreq(nperseg, 1.0 / fs), dtype=np.float64),
        gxx=g[:, :n_in, :n_in], gyx=g[:, n_in:, :n_in], gyy=g[:, n_in:, n_in:],
        n_segments=int(n_seg), input_names=in_names, output_names=out_names,
        input_units=in_units, output_units=out_units,
    )


def _ratio_units(spec: CrossSpectra) -> tuple[tuple[str, ...], tuple[str, ...]]:
    return spec.input_units, spec.output_units


def multiple_coherence(spec: CrossSpectra) -> FloatArray:
    """Multiple coherence of each output with all inputs, ``(n_freq, n_out)``, in [0, 1]."""
    h = _solve_h1(spec)
    num = np.einsum("foi,foi->fo", h, spec.gyx.conj()).real
    den = np.einsum("foo->fo", spec.gyy).real
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.clip(np.where(den > 0, num / den, 0.0), 0.0, 1.0)


def ordinary_coherence(spec: CrossSpectra) -> FloatArray:
    """Ordinary coherence of every output with every input, ``(n_freq, n_out, n_in)``."""
    gxx = np.einsum("fii->fi", spec.gxx).real
    gyy = np.einsum("foo->fo", spec.gyy).real
    den = gyy[:, :, None] * gxx[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, np.abs(spec.gyx) ** 2 / den, 0.0)


def _solve_h1(spec: CrossSpectra) -> ComplexArray:
    # H Gxx = Gyx  <=>  Gxx^T H^T = Gyx^T
    try:
        ht = np.linalg.solve(spec.gxx.transpose(0, 2, 1), spec.gyx.transpose(0, 2, 1))
    except np.linalg.LinAlgError:
        # a singular line (e.g. DC after detrending): least squares line by line
        ht = np.stack([np.linalg.lstsq(a.T, b.T, rcond=None)[0]
                       for a, b in zip(spec.gxx, spec.gyx, strict=True)])
    return np.asarray(ht.transpose(0, 2, 1), dtype=np.complex128)


def _frf(spec: CrossSpectra, h: ComplexArray, estimator: str, **extra: str) -> FRF:
    in_u, out_u = _ratio_units(spec)
    meta = {"estimator": estimator, "n_segments": str(spec.n_segments),
            "line_spacing_hz": repr(float(spec.frequencies[1] - spec.frequencies[0]))
            if spec.frequencies.size > 1 else "0"}
    meta.update(extra)
    return FRF(h, spec.frequencies, spec.input_names, spec.output_names,
               input_units=in_u, output_units=out_u,
               coherence=multiple_coherence(spec), metadata=meta)


def h1_from_spectra(spec: CrossSpectra) -> FRF:
    """``H1 = Gyx Gxx^-1`` with the multiple coherence attached."""
    return _frf(spec, _solve_h1(spec), "H1")


def hv_from_spectra(spec: CrossSpectra) -> FRF:
    """The Hv (total least squares) estimate with the multiple coherence attached."""
    n_f, n_out, n_in = spec.gyx.shape
    c = np.empty((n_f, n_out, n_in + 1, n_in + 1), dtype=np.complex128)
    c[:, :, :n_in, :n_in] = spec.gxx[:, None]
    c[:, :, n_in, :n_in] = spec.gyx
    c[:, :, :n_in, n_in] = spec.gyx.conj()
    c[:, :, n_in, n_in] = np.einsum("foo->fo", spec.gyy)
    # Hermitian eigenproblem; eigh returns ascending eigenvalues
    _, vec = np.linalg.eigh(c)
    b = vec[..., 0]                                      # (n_f, n_out, n_in+1)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -b[..., :n_in].conj() / b[..., n_in:].conj()
    h = np.where(np.isfinite(h), h, 0.0)
    return _frf(spec, h, "Hv")


def h1(inputs: object, outputs: object, sample_rate: float | None = None, **welch: object) -> FRF:
    """H1 estimate from input and output records (keywords as :func:`cross_spectra`)."""
    return h1_from_spectra(cross_spectra(inputs, outputs, sample_rate, **welch))  # type: ignore[arg-type]


def hv(inputs: object, outputs: object, sample_rate: float | None = None, **welch: object) -> FRF:
    """Hv estimate from input and output records (keywords as :func:`cross_spectra`)."""
    return hv_from_spectra(cross_spectra(inputs, outputs, sample_rate, **welch))  # type: ignore[arg-type]


def multisine(
    inputs: Sequence[object],
    outputs: Sequence[object],
    *,
    sample_rate: float,
    period: int,
    start: int,
    n_periods: int,
    lines: ArrayLike,
    n_realisations: int,
    input_names: Sequence[str] | None = None,
    output_names: Sequence[str] | None = None,
    input_units: Sequence[str] | None = None,
    output_units: Sequence[str] | None = None,
) -> FRF:
    """Multisine FRF estimate (thesis eq. 3.6) averaged over periods and realisations.

    Args:
        inputs, outputs: one record per experiment, ``(n_samples, n_in)`` and
            ``(n_samples, n_out)`` (TimeHistory or arrays), experiments ordered
            realisation by realisation, ``n_exp = n_realisations * M`` with ``M >= n_in``
            experiments per realisation (an orthogonal set).
        sample_rate: Hz.
        period: samples per period.
        start: index of the first steady-state sample (transient periods discarded).
        n_periods: number of steady periods used from ``start``.
        lines: DFT bin indices (of a ``period``-point DFT) that carry excitation.
        n_realisations: number of independent random-phase realisations.

    Returns:
        The FRF on the excited lines. ``noise_variance`` is the variance of the averaged
        estimate due to noise (from the scatter over periods, propagated through
        ``Xbar^-1``; needs ``n_periods >= 2``, else NaN-free zeros are not claimed and
        the field is None). ``distortion_variance`` is the variance of the averaged
        estimate due to stochastic non-linear distortions: the scatter over
        realisations minus the noise part (needs ``n_realisations >= 2``).
    """
    if len(inputs) != len(outputs) or not inputs:
        raise SignalError(f"multisine needs equal, non-zero numbers of input and output records "
                          f"(got {len(inputs)} and {len(outputs)})")
    n_exp = len(inputs)
    if n_realisations < 1 or n_exp % n_realisations:
        raise SignalError(f"{n_exp} experiments do not split into {n_realisations} realisations")
    m = n_exp // n_realisations
    lines = np.asarray(lines, dtype=int)
    stop = start + n_periods * period
    xs, ys = [], []
    for k, (u, y) in enumerate(zip(inputs, outputs, strict=True)):
        ua = _as_array(_data(u), f"input record {k}")
        ya = _as_array(_data(y), f"output record {k}")
        if ua.shape[0] < stop or ya.shape[0] < stop:
            raise SignalError(f"experiment {k}: {min(ua.shape[0], ya.shape[0])} samples, "
                              f"{stop} needed for {n_periods} periods of {period} from {start}")
        # (P, n_chan, n_lines) spectra of every period
        seg_u = ua[start:stop].reshape(n_periods, period, -1)
        seg_y = ya[start:stop].reshape(n_periods, period, -1)
        xs.append(np.fft.rfft(seg_u, axis=1)[:, lines, :])
        ys.append(np.fft.rfft(seg_y, axis=1)[:, lines, :])
    x = np.array(xs)        # (n_exp, P, n_lines, n_in)
    y = np.array(ys)        # (n_exp, P, n_lines, n_out)
    n_in, n_out = x.shape[-1], y.shape[-1]
    if m < n_in:
        raise SignalError(f"{m} experiments per realisation cannot identify {n_in} inputs")
    x = x.reshape(n_realisations, m, n_periods, lines.size, n_in)
    y = y.reshape(n_realisations, m, n_periods, lines.size, n_out)
    xbar = x.mean(axis=2)   # (R, M, L, n_in)
    ybar = y.mean(axis=2)   # (R, M, L, n_out)
    # per realisation and line: Ybar (n_out, M) = H Xbar (n_in, M)
    xm = xbar.transpose(0, 2, 3, 1)   # (R, L, n_in, M)
    ym = ybar.transpose(0, 2, 3, 1)   # (R, L, n_out, M)
    xpinv = np.linalg.pinv(xm)        # (R, L, M, n_in)
    h_r = ym @ xpinv                  # (R, L, n_out, n_in)
    h = h_r.mean(axis=0)
    noise = None
    if n_periods >= 2:
        # variance of the period mean of each output spectrum, per experiment
        var_y = (np.abs(y - ybar[:, :, None]) ** 2).sum(axis=2) / (n_periods - 1)
        var_ybar = var_y / n_periods                       # (R, M, L, n_out)
        # H_r[o, i] = sum_m Ybar[o, m] Xpinv[m, i]  -> var = sum_m var[o, m] |Xpinv[m, i]|^2
        v = np.einsum("rmlo,rlmi->rloi", var_ybar, np.abs(xpinv) ** 2)
        noise = v.mean(axis=0) / n_realisations           # variance of the realisation mean
    distortion = None
    if n_realisations >= 2:
        total = (np.abs(h_r - h) ** 2).sum(axis=0) / (n_realisations - 1) / n_realisations
        distortion = np.maximum(total - (noise if noise is not None else 0.0), 0.0)
    freqs = lines * sample_rate / period
    if input_names is None:
        input_names = _labels(inputs[0], n_in, "in")[0]
        input_units = input_units or _labels(inputs[0], n_in, "in")[1]
    if output_names is None:
        output_names = _labels(outputs[0], n_out, "out")[0]
        output_units = output_units or _labels(outputs[0], n_out, "out")[1]
    # multiple coherence analogue: share of the output power the linear model explains
    pred = np.einsum("loi,rmli->rmlo", h, xbar)
    res = np.abs(y - pred[:, :, None]) ** 2
    tot = np.abs(y) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = 1.0 - res.sum(axis=(0, 1, 2)) / tot.sum(axis=(0, 1, 2))
    coh = np.clip(np.where(np.isfinite(coh), coh, 0.0), 0.0, 1.0)
    meta = {"estimator": "multisine (eq. 3.6)", "period": str(period), "n_periods": str(n_periods),
            "n_realisations": str(n_realisations), "experiments_per_realisation": str(m),
            "line_spacing_hz": repr(sample_rate / period)}
    return FRF(h, freqs, input_names, output_names, input_units=input_units,
               output_units=output_units, coherence=coh, noise_variance=noise,
               distortion_variance=distortion, metadata=meta)


def period_noise(
    outputs: Sequence[object],
    *,
    sample_rate: float,
    period: int,
    start: int,
    n_periods: int,
    band: tuple[float, float],
) -> FloatArray:
    """RMS of the noise of one period of every output in ``band`` (Hz), ``(n_out,)``.

    The records are steady periodic experiments (a multisine set): every period is the
    same drive played again, so what differs between the periods of one experiment is
    noise (sensor noise and whatever of the rig does not repeat), not the non-linear
    distortion, which is periodic too. Per DFT bin the variance over the periods is
    averaged over the experiments and summed over the bins of ``band``: the noise RMS
    a record of the outputs carries in that band (thesis eq. 7.3's band). Needs
    ``n_periods >= 2``.
    """
    if n_periods < 2:
        raise SignalError("the period noise needs at least 2 periods per experiment")
    f = np.fft.rfftfreq(period, 1.0 / sample_rate)
    sel = (f >= band[0]) & (f <= band[1]) & (f > 0)
    stop = start + n_periods * period
    total: FloatArray | None = None
    for k, y in enumerate(outputs):
        ya = _as_array(_data(y), f"output record {k}")
        if ya.shape[0] < stop:
            raise SignalError(f"experiment {k}: {ya.shape[0]} samples, {stop} needed")
        seg = np.fft.rfft(ya[start:stop].reshape(n_periods, period, -1), axis=1)[:, sel, :]
        var = (np.abs(seg - seg.mean(axis=0)) ** 2).sum(axis=0) / (n_periods - 1)   # (bins, n_out)
        total = var if total is None else total + var
    assert total is not None
    mean = total / len(outputs)
    # a one-sided bin of magnitude |c| of a period-point DFT carries the power 2 |c|^2 / N^2
    return np.asarray(np.sqrt(2.0 * mean.sum(axis=0)) / period, dtype=np.float64)
