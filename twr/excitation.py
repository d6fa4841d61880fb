"""Identification excitation: orthogonal random-phase multisines and band-limited noise.

Multisines (:func:`orthogonal_multisine`) are periodic: every experiment is one
period of ``period`` samples played cyclically as

    fade-in | settle (cyclic prefix, discarded) | n_periods steady periods | fade-out

so that the steady periods see the rig in periodic steady state (the transient
periods are discarded, thesis ch. 3.3.2) and the drive starts and ends at home with
half-cosine tapers. An orthogonal set of ``M = n_in`` experiments gives input ``i`` in
experiment ``m`` the line spectrum ``A_i(f) exp(j phi_i(f)) T[i, m]`` with random
phases ``phi`` and the unitary-scaled DFT matrix ``T[i, m] = exp(-2 pi j i m / M)``, so
the ``(n_in, M)`` input matrix at every line is ``diag(A e^{j phi}) T``: condition
number ``max A / min A`` (1 for equal amplitudes), whatever the frequency.
Several realisations (new phases) separate the noise from the non-linear
distortions (:func:`shakerlab.twr.estimate.multisine`).

:func:`band_limited_noise` gives non-periodic Gaussian noise for the H1/Hv estimators.

Amplitudes are spectral *densities* of the drive (unit/sqrt(Hz)); :func:`shaped_density`
derives them from the targets through an (approximate) inverse model, so that the rig
responds at the targets' level and spectral shape, which gives the best linear
approximation of the non-linear rig at its operating point (thesis ch. 7.1.2).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import SignalError
from shakerlab.windows import half_cosine_window

__all__ = [
    "MultisineSet",
    "band_lines",
    "band_limited_noise",
    "fade_window",
    "line_amplitudes",
    "orthogonal_multisine",
    "shaped_density",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
Density = Callable[[FloatArray], FloatArray] | ArrayLike | None


def band_lines(period: int, sample_rate: float, band: tuple[float, float]) -> NDArray[np.int64]:
    """DFT bins ``k`` of a ``period``-point DFT with ``band[0] <= k fs / period <= band[1]``.

    DC and Nyquist are never excited.
    """
    f = np.arange(period // 2 + 1) * sample_rate / period
    k = np.flatnonzero((f >= band[0]) & (f <= band[1]))
    k = k[(k > 0) & (k < (period + 1) // 2)]
    if k.size == 0:
        raise SignalError(
            f"no DFT line of a {period}-sample period at {sample_rate:g} Hz lies in "
            f"{band[0]:g}-{band[1]:g} Hz"
        )
    return k


def fade_window(n: int, n_fade_in: int, n_fade_out: int | None = None) -> FloatArray:
    """``(n,)`` ones with half-cosine ramps: sample 0 and sample ``n-1`` are 0.

    The fade-in is :func:`shakerlab.windows.half_cosine_window`'s; the fade-out of ``k``
    samples is its ramp of ``k + 1`` samples reversed, from 1 down, with the last sample
    set to 0 (one sample later than the mirror image of the fade-in), as the excitation and
    the engine's records have always been faded.
    """
    n_fade_out = n_fade_in if n_fade_out is None else n_fade_out
    if n_fade_in < 0 or n_fade_out < 0 or n_fade_in + n_fade_out > n:
        raise SignalError(f"fades {n_fade_in}+{n_fade_out} samples do not fit {n} samples")
    w = half_cosine_window(n, n_fade_in, 0)
    if n_fade_out:
        w[n - n_fade_out:] = half_cosine_window(n_fade_out + 1, n_fade_out, 0)[::-1][:n_fade_out]
        w[-1] = 0.0
    return w


def _density(density: Density, f: FloatArray, n_ch: int) -> FloatArray:
    if density is None:
        return np.ones((f.size, n_ch))
    d = density(f) if callable(density) else density
    arr = np.asarray(d, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None] if arr.size == f.size else np.broadcast_to(arr, (f.size, arr.size))
    arr = np.broadcast_to(arr, (f.size, n_ch)).astype(float)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise SignalError("excitation density must be finite and >= 0")
    return arr


def line_amplitudes(density: FloatArray, period: int, sample_rate: float) -> FloatArray:
    """rfft-bin magnitudes of a ``period``-sample multisine whose one-sided PSD is ``density**2``.

    A line of bin magnitude ``|c|`` carries the power ``2 |c|^2 / N^2``; matching it to
    ``S(f) df`` with ``df = fs / N`` gives ``|c| = N sqrt(S df / 2)``.
    """
    df = sample_rate / period
    return period * np.sqrt(np.asarray(density) ** 2 * df / 2.0)


@dataclass(frozen=True)
class MultisineSet:
    """An orthogonal set of periodic multisine experiments.

    Attributes:
        sample_rate: Hz.
        period: samples per period.
        lines: excited DFT bins ``(n_lines,)``.
        spectra: rfft bins of one period of every experiment, ``(R, M, n_lines, n_in)``.
        n_periods: steady periods per experiment (measured).
        n_settle: cyclic-prefix samples after the fade-in, discarded.
        n_fade: fade-in and fade-out samples.
    """

    sample_rate: float
    period: int
    lines: NDArray[np.int64]
    spectra: ComplexArray
    n_periods: int
    n_settle: int
    n_fade: int

    @property
    def n_realisations(self) -> int:
        return int(self.spectra.shape[0])

    @property
    def experiments_per_realisation(self) -> int:
        return int(self.spectra.shape[1])

    @property
    def n_experiments(self) -> int:
        return self.n_realisations * self.experiments_per_realisation

    @property
    def n_inputs(self) -> int:
        return int(self.spectra.shape[3])

    @property
    def frequencies(self) -> FloatArray:
        """Excited line frequencies, Hz."""
        return self.lines * self.sample_rate / self.period

    @property
    def start(self) -> int:
        """Index of the first steady sample of an experiment record."""
        return self.n_fade + self.n_settle

    @property
    def n_samples(self) -> int:
        """Samples per experiment record."""
        return 2 * self.n_fade + self.n_settle + self.n_periods * self.period

    @property
    def duration(self) -> float:
        """Total playing time of all experiments, s."""
        return self.n_experiments * self.n_samples / self.sample_rate

    def period_signal(self, experiment: int) -> FloatArray:
        """One period of experiment ``experiment`` (realisation-major order), ``(period, n_in)``."""
        r, m = divmod(int(experiment), self.experiments_per_realisation)
        spec = np.zeros((self.period // 2 + 1, self.n_inputs), dtype=np.complex128)
        spec[self.lines] = self.spectra[r, m]
        return np.fft.irfft(spec, self.period, axis=0)

    def signal(self, experiment: int) -> FloatArray:
        """The whole played record of one experiment, ``(n_samples, n_in)``."""
        per = self.period_signal(experiment)
        idx = (np.arange(self.n_samples) - self.start) % self.period
        return per[idx] * fade_window(self.n_samples, self.n_fade)[:, None]

    def signals(self) -> Iterator[FloatArray]:
        for e in range(self.n_experiments):
            yield self.signal(e)

    def scaled(self, factor: float | ArrayLike) -> MultisineSet:
        """The same set with every input scaled by ``factor`` (scalar or ``(n_in,)``)."""
        return replace(self, spectra=self.spectra * np.asarray(factor, dtype=float))


def orthogonal_multisine(
    n_inputs: int,
    *,
    sample_rate: float,
    period: int,
    band: tuple[float, float],
    density: Density = None,
    n_realisations: int = 1,
    n_periods: int = 2,
    settle: float = 1.0,
    fade: float = 0.5,
    seed: int | np.random.Generator | None = 0,
) -> MultisineSet:
    """An orthogonal random-phase multisine set for ``n_inputs`` drives.

    Args:
        n_inputs: number of drive channels; each realisation has ``n_inputs`` experiments.
        sample_rate: Hz.
        period: samples per period (the line spacing is ``sample_rate / period``).
        band: excited band, Hz.
        density: drive amplitude spectral density (unit/sqrt(Hz)) at the line
            frequencies: a callable ``f (n,) -> (n, n_inputs)``, an array, or None for 1.
        n_realisations: independent phase realisations.
        n_periods: steady periods per experiment (>= 2 for the noise variance).
        settle: cyclic-prefix time for the transients to die out, s (discarded).
        fade: fade-in/out time, s.
        seed: random-phase seed or generator.
    """
    if n_inputs < 1 or period < 4 or n_periods < 1 or n_realisations < 1:
        raise SignalError("orthogonal_multisine needs n_inputs, n_realisations, n_periods >= 1 "
                          "and a period of at least 4 samples")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    lines = band_lines(period, sample_rate, band)
    f = lines * sample_rate / period
    amp = line_amplitudes(_density(density, f, n_inputs), period, sample_rate)   # (L, n_in)
    m = n_inputs
    t = np.exp(-2j * np.pi * np.outer(np.arange(n_inputs), np.arange(m)) / m)   # (n_in, M)
    phases = np.exp(2j * np.pi * rng.random((n_realisations, lines.size, n_inputs)))
    base = amp[None] * phases                                                  # (R, L, n_in)
    spectra = base[:, None, :, :] * t.T[None, :, None, :]                      # (R, M, L, n_in)
    return MultisineSet(
        sample_rate=float(sample_rate), period=int(period), lines=lines,
        spectra=spectra, n_periods=int(n_periods),
        n_settle=int(round(settle * sample_rate)), n_fade=int(round(fade * sample_rate)),
    )


def band_limited_noise(
    n_samples: int,
    n_channels: int,
    *,
    sample_rate: float,
    band: tuple[float, float],
    density: Density = None,
    fade: float = 0.5,
    seed: int | np.random.Generator | None = 0,
) -> FloatArray:
    """Independent Gaussian noise per channel, ``(n_samples, n_channels)``.

    White noise is shaped in the frequency domain to the one-sided amplitude spectral
    density ``density`` (unit/sqrt(Hz), zero outside ``band``) and tapered at both ends
    over ``fade`` s.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    n = int(n_samples)
    f = np.asarray(np.fft.rfftfreq(n, 1.0 / sample_rate), dtype=np.float64)
    shape = _density(density, f, n_channels).copy()
    shape[(f < band[0]) | (f > band[1])] = 0.0
    # unit-variance white noise has the one-sided PSD 2/fs
    white = np.fft.rfft(rng.standard_normal((n, n_channels)), axis=0)
    x = np.fft.irfft(white * shape * np.sqrt(sample_rate / 2.0), n, axis=0)
    return x * fade_window(n, int(round(fade * sample_rate)))[:, None]


def shaped_density(
    target_psd: ComplexArray,
    inverse: ComplexArray,
) -> FloatArray:
    """Drive amplitude densities that would reproduce a target's PSD, ``(n_f, n_in)``.

    Args:
        target_psd: the targets' cross-spectral density matrices ``(n_f, n_out, n_out)``.
        inverse: an inverse model ``(n_f, n_in, n_out)`` at the same lines.

    Returns ``sqrt(diag(Hinv S_tt Hinv^H))``: each drive gets the level and spectral
    shape it needs for the targets, but as independent (identifiable) signals.
    """
    s_dd = np.einsum("fio,fop,fjp->fij", inverse, target_psd, inverse.conj())
    return np.sqrt(np.maximum(np.einsum("fii->fi", s_dd).real, 0.0))

