"""Conditioning of time histories: resampling, detrending, filtering, integration, ...

Every function takes a :class:`~shakerlab.signals.TimeHistory` and returns a new one;
all channels are processed at once along the sample axis (axis 0 of
``data (n_samples, n_channels)``). Times and frequencies are in s and Hz.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction

import numpy as np
import scipy.fft
import scipy.signal

from shakerlab.errors import SignalError
from shakerlab.signals.history import Channel, TimeHistory
from shakerlab.units import integral_unit
from shakerlab.windows import half_cosine_window

__all__ = [
    "concatenate",
    "detrend",
    "filter",
    "integrate",
    "resample",
    "taper",
    "trim",
]


def _rational(ratio: float, max_denominator: int) -> Fraction:
    return Fraction(ratio).limit_denominator(max_denominator)


def resample(
    history: TimeHistory,
    rate: float,
    *,
    max_denominator: int = 10000,
    rtol: float = 1e-9,
) -> TimeHistory:
    """Resample to ``rate`` Hz by polyphase filtering (:func:`scipy.signal.resample_poly`).

    The rate ratio ``rate / history.sample_rate`` is approximated by ``up / down`` with
    ``down <= max_denominator``; the output rate is exactly ``sample_rate * up / down``.
    The anti-alias filter is scipy's default Kaiser-windowed FIR (beta 5) with cut-off
    at the lower of the two Nyquist frequencies; the ends are padded by linear
    extrapolation (``padtype="line"``) so that a non-zero mean does not ring at the edges.
    Output length ``ceil(n_samples * up / down)``.

    Raises:
        SignalError: ``rate`` not finite and > 0, or not representable as ``up/down``
            within ``rtol`` (relative).
    """
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise SignalError(f"resample rate must be finite and > 0 Hz, got {rate!r}")
    fs = history.sample_rate
    frac = _rational(rate / fs, max_denominator)
    if frac.numerator == 0:
        raise SignalError(f"resample rate {rate!r} Hz is too low for {fs:g} Hz data")
    actual = fs * frac.numerator / frac.denominator
    if abs(actual - rate) > rtol * rate:
        raise SignalError(
            f"cannot resample {fs:g} Hz to {rate!r} Hz as a ratio up/down with down <= "
            f"{max_denominator} (best {frac.numerator}/{frac.denominator} gives {actual!r} Hz)"
        )
    if frac == 1:
        return history.with_data(history.data)
    if history.n_samples == 0:
        return history.with_data(np.empty((0, history.n_channels)), sample_rate=actual)
    y = scipy.signal.resample_poly(
        history.data, frac.numerator, frac.denominator, axis=0, padtype="line"
    )
    # actual equals rate within rtol: report the rate asked for, not its float noise
    return history.with_data(y, sample_rate=float(rate))


def detrend(history: TimeHistory, kind: str = "constant") -> TimeHistory:
    """Remove the mean (``kind="constant"``) or a least-squares line (``"linear"``)."""
    if kind not in ("constant", "linear"):
        raise SignalError(f"detrend kind must be 'constant' or 'linear', not {kind!r}")
    if history.n_samples == 0:
        return history
    return history.with_data(scipy.signal.detrend(history.data, axis=0, type=kind))


def _check_frequency(f: float, fs: float, what: str) -> float:
    try:
        f = float(f)
    except (TypeError, ValueError):
        raise SignalError(f"{what} {f!r} is not a number") from None
    if not (math.isfinite(f) and 0.0 < f < fs / 2.0):
        raise SignalError(
            f"{what} {f!r} Hz must lie strictly between 0 and the Nyquist frequency {fs / 2:g} Hz"
        )
    return f


def filter(  # noqa: A001 - the name the API asks for
    history: TimeHistory,
    kind: str,
    cutoff: float | tuple[float, float],
    order: int = 4,
) -> TimeHistory:
    """Zero-phase Butterworth filter (second-order sections, forward and backward).

    Args:
        history: the record.
        kind: ``"highpass"``, ``"lowpass"`` or ``"bandpass"``.
        cutoff: Hz; a pair ``(f_low, f_high)`` for ``"bandpass"``.
        order: Butterworth order of the single pass; filtering forward and backward
            (:func:`scipy.signal.sosfiltfilt`) squares the magnitude response (so the
            gain at the cut-off is 1/2, -6 dB) and makes the phase exactly zero.

    Raises:
        SignalError: unknown kind, a cut-off outside (0, Nyquist), or a record too short
            for the filter's edge padding.
    """
    fs = history.sample_rate
    if kind not in ("highpass", "lowpass", "bandpass"):
        raise SignalError(f"filter kind must be 'highpass', 'lowpass' or 'bandpass', not {kind!r}")
    if not isinstance(order, int) or order < 1:
        raise SignalError(f"filter order must be a positive integer, got {order!r}")
    wn: float | list[float]
    if kind == "bandpass":
        if not isinstance(cutoff, Sequence) or len(cutoff) != 2:
            raise SignalError(f"bandpass cutoff must be a pair (f_low, f_high), got {cutoff!r}")
        lo = _check_frequency(cutoff[0], fs, "bandpass low cutoff")
        hi = _check_frequency(cutoff[1], fs, "bandpass high cutoff")
        if not lo < hi:
            raise SignalError(f"bandpass cutoff {cutoff!r}: low must be below high")
        wn = [lo, hi]
    else:
        if isinstance(cutoff, Sequence):
            raise SignalError(f"{kind} cutoff must be one frequency, got {cutoff!r}")
        wn = _check_frequency(cutoff, fs, f"{kind} cutoff")
    sos = scipy.signal.butter(order, wn, btype=kind, fs=fs, output="sos")
    try:
        y = scipy.signal.sosfiltfilt(sos, history.data, axis=0)
    except ValueError as exc:
        raise SignalError(
            f"record of {history.n_samples} samples is too short for an order-{order} "
            f"{kind} filter: {exc}"
        ) from None
    return history.with_data(y)


def integrate(
    history: TimeHistory,
    times: int = 1,
    *,
    band: tuple[float, float | None],
    names: Sequence[str] | None = None,
) -> TimeHistory:
    """Band-limited, drift-free integration in the frequency domain.

    Each channel is transformed by a real FFT over the whole record, multiplied by
    ``1 / (j 2 pi f)^times`` for ``band[0] <= f <= band[1]`` and by zero elsewhere
    (DC included, hence no drift), and transformed back. The record is treated as
    periodic; a record that does not start and end at the same level leaks, so taper
    or detrend it first when that matters.

    Units follow the integration: ``m/s^2 -> m/s -> m``, ``rad/s^2 -> rad/s -> rad``;
    a channel in ``g`` or ``mm/s^2`` is converted to SI before integrating.

    Args:
        history: the record.
        times: 1 (acceleration to velocity) or 2 (to displacement).
        band: ``(f_low, f_high)`` Hz, ``0 < f_low < f_high``; ``f_high`` None means up
            to the Nyquist frequency.
        names: channels to integrate (default: all); the others pass unchanged.

    Raises:
        SignalError: bad ``times`` or ``band``, or a channel whose unit has no known
            integral (naming the channel).
    """
    if times not in (1, 2):
        raise SignalError(f"integrate times must be 1 or 2, got {times!r}")
    fs = history.sample_rate
    try:
        f_lo, f_hi = band
    except (TypeError, ValueError):
        raise SignalError(f"integrate band must be a pair (f_low, f_high), got {band!r}") from None
    f_lo = _check_frequency(f_lo, fs, "integration band low edge")
    f_hi = fs / 2.0 if f_hi is None else float(f_hi)
    if not (math.isfinite(f_hi) and f_lo < f_hi <= fs / 2.0):
        raise SignalError(
            f"integration band {band!r}: need 0 < f_low < f_high <= Nyquist ({fs / 2:g} Hz)"
        )
    idx = list(range(history.n_channels)) if names is None else [history.index(n) for n in names]
    chans = list(history.channels)
    factors = np.ones(history.n_channels)
    for i in idx:
        ch = chans[i]
        unit = ch.unit
        out_unit = unit
        for _ in range(times):
            try:
                out_unit, factor = integral_unit(out_unit)
            except SignalError as exc:
                raise SignalError(f"channel {ch.name!r}: cannot integrate: {exc}") from None
            factors[i] *= factor
        chans[i] = Channel(ch.name, out_unit, ch.description)
    n = history.n_samples
    y = np.array(history.data, dtype=np.float64, copy=True)
    if n == 0 or not idx:
        return history.with_data(y, channels=chans)
    freqs = np.fft.rfftfreq(n, d=1.0 / fs)
    keep = (freqs >= f_lo) & (freqs <= f_hi)
    h = np.zeros(freqs.shape, dtype=np.complex128)
    h[keep] = 1.0 / (2j * np.pi * freqs[keep]) ** times
    spec = scipy.fft.rfft(y[:, idx] * factors[idx], axis=0)
    y[:, idx] = scipy.fft.irfft(spec * h[:, None], n=n, axis=0)
    return history.with_data(y, channels=chans)


def _index(t: float, fs: float, what: str) -> int:
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise SignalError(f"{what} {t!r} is not a number of seconds") from None
    if not math.isfinite(t):
        raise SignalError(f"{what} {t!r} s is not finite")
    return int(round(t * fs))


def trim(history: TimeHistory, start: float = 0.0, stop: float | None = None) -> TimeHistory:
    """Samples from ``start`` to ``stop`` seconds (``stop`` exclusive; None = to the end).

    Times are rounded to the nearest sample: the result holds samples
    ``round(start*fs) .. round(stop*fs) - 1``.

    Raises:
        SignalError: ``start`` < 0, ``stop`` beyond the record, or ``stop <= start``.
    """
    fs = history.sample_rate
    i0 = _index(start, fs, "trim start")
    i1 = history.n_samples if stop is None else _index(stop, fs, "trim stop")
    if i0 < 0 or i1 > history.n_samples or i1 <= i0:
        raise SignalError(
            f"trim {start!r}..{stop!r} s is outside the record 0..{history.duration:g} s "
            "or empty"
        )
    return history[i0:i1]


def taper(history: TimeHistory, fade_in: float, fade_out: float | None = None) -> TimeHistory:
    """Half-cosine fade-in over ``fade_in`` s and fade-out over ``fade_out`` s.

    The fade-in multiplies sample ``k < N`` by ``(1 - cos(pi k / N)) / 2`` with
    ``N = round(fade_in * fs)`` (the first sample becomes 0); the fade-out mirrors it so
    the last sample becomes 0. ``fade_out`` defaults to ``fade_in``.

    Raises:
        SignalError: negative fades, or fades longer together than the record.
    """
    fs = history.sample_rate
    fade_out = fade_in if fade_out is None else fade_out
    n_in = _index(fade_in, fs, "fade-in")
    n_out = _index(fade_out, fs, "fade-out")
    if n_in < 0 or n_out < 0:
        raise SignalError(f"fade lengths must be >= 0 s, got {fade_in!r}, {fade_out!r}")
    if n_in + n_out > history.n_samples:
        raise SignalError(
            f"fade-in {fade_in!r} s + fade-out {fade_out!r} s exceed the record "
            f"({history.duration:g} s)"
        )
    w = half_cosine_window(history.n_samples, n_in, n_out)
    return history.with_data(history.data * w[:, None])


def concatenate(histories: Sequence[TimeHistory]) -> TimeHistory:
    """Join histories end to end.

    All must share the sample rate and the channel names and units, in the same order;
    channels, descriptions and metadata come from the first.

    Raises:
        SignalError: an empty sequence, or a rate, channel or unit mismatch (naming it).
    """
    items = list(histories)
    if not items:
        raise SignalError("concatenate needs at least one history")
    first = items[0]
    for k, h in enumerate(items[1:], 1):
        if not isinstance(h, TimeHistory):
            raise SignalError(f"item {k} is a {type(h).__name__}, not a TimeHistory")
        if h.sample_rate != first.sample_rate:
            raise SignalError(
                f"history {k} is sampled at {h.sample_rate:g} Hz, the first at "
                f"{first.sample_rate:g} Hz"
            )
        if h.names != first.names:
            raise SignalError(f"history {k} has channels {h.names}, the first {first.names}")
        for a, b in zip(first.channels, h.channels, strict=True):
            if a.unit != b.unit:
                raise SignalError(
                    f"channel {a.name!r} is in {b.unit!r} in history {k} but {a.unit!r} "
                    "in the first"
                )
    return first.with_data(np.concatenate([h.data for h in items], axis=0))
