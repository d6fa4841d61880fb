"""Transmissibility of a suspension from recorded input and output motion.

:func:`transmissibility` estimates, per DOF, the H1 frequency response from the
suspension's input (the cab base: the platform) to its output (the cab floor), ``H1 =
P_xy / P_xx`` from Welch-averaged cross- and auto-spectra (scipy.signal.csd / welch,
Hann window, 50 % overlap), together with the ordinary coherence. H1 minimises the
effect of output noise, which is where the cab's noise sits (its accelerometers and the
end-zone non-linearity of the mounts appear as output "noise" to a linear estimator).

:func:`peak` finds the largest magnitude of one DOF's transmissibility in a band and
refines it by a least-squares cubic (in log frequency, linear gain) through the
crown of the peak, which puts the peak between lines of the Welch grid and averages
out the estimate's scatter over the lines.

Units: input and output in the same unit per DOF (m/s^2 or rad/s^2), so the
transmissibility is a ratio; frequencies in Hz.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import SignalError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.signals import TimeHistory

__all__ = ["Peak", "Transmissibility", "peak", "transmissibility"]



@dataclass(frozen=True)
class Peak:
    """The maximum of a transmissibility magnitude: ``frequency`` Hz and ``gain`` (ratio)."""

    frequency: float
    gain: float


@dataclass(frozen=True)
class Transmissibility:
    """Per-DOF transmissibility, input -> output.

    Attributes:
        frequency: ``(n_f,)`` Hz.
        dofs: the DOF names of the columns.
        h: ``(n_f, n_dof)`` complex H1 estimates, output / input of the same DOF.
        coherence: ``(n_f, n_dof)`` ordinary coherence, 0..1.
        segment: Welch segment length, samples.
        averages: number of (overlapping) segments averaged.
    """

    frequency: NDArray[np.float64]
    dofs: tuple[str, ...]
    h: NDArray[np.complex128]
    coherence: NDArray[np.float64]
    segment: int
    averages: int

    def magnitude(self, dof: str) -> NDArray[np.float64]:
        """``|H|`` of one DOF, ``(n_f,)``."""
        return np.abs(self.h[:, self._col(dof)])

    def _col(self, dof: str) -> int:
        try:
            return self.dofs.index(dof)
        except ValueError:
            raise SignalError(f"no transmissibility for DOF {dof!r} (have {list(self.dofs)})") from None

    def peak(self, dof: str = "z", band: tuple[float, float] = (0.7, 10.0)) -> Peak:
        """The largest ``|H|`` of ``dof`` in ``band`` Hz (see :func:`peak`)."""
        return peak(self.frequency, self.magnitude(dof), band)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: frequency, per-DOF magnitude and coherence lists."""
        return {
            "frequency": self.frequency.tolist(),
            "segment": self.segment,
            "averages": self.averages,
            "magnitude": {d: self.magnitude(d).tolist() for d in self.dofs},
            "coherence": {d: self.coherence[:, i].tolist() for i, d in enumerate(self.dofs)},
        }


def transmissibility(
    inp: TimeHistory,
    out: TimeHistory,
    *,
    dofs: Sequence[str] = DOF_NAMES,
    resolution: float = 0.1,
    band: tuple[float, float] = (0.0, 40.0),
) -> Transmissibility:
    """H1 transmissibility per DOF from ``inp`` to ``out``.

    Args:
        inp: suspension input (platform) with the channels ``dofs``.
        out: suspension output (cab floor) with the same channels, rate and length.
        dofs: DOF channel names to estimate.
        resolution: wanted frequency resolution, Hz; the Welch segment is the next power
            of two of ``fs / resolution`` samples, shortened to a quarter of the record
            if the record is too short (so that at least 7 half-overlapping segments
            are averaged).
        band: frequencies kept in the result, Hz.

    Raises:
        SignalError: missing channels, rates or lengths that differ, a record shorter
            than 64 samples, a unit mismatch between input and output.
    """
    from scipy import signal

    if inp.sample_rate != out.sample_rate:
        raise SignalError(
            f"input and output sample rates differ: {inp.sample_rate} Hz and {out.sample_rate} Hz"
        )
    if inp.n_samples != out.n_samples:
        raise SignalError(f"input has {inp.n_samples} samples but output has {out.n_samples}")
    if inp.n_samples < 64:
        raise SignalError(f"record of {inp.n_samples} samples is too short for a transmissibility")
    for d in dofs:
        for what, rec in (("input", inp), ("output", out)):
            if d not in rec.names:
                raise SignalError(f"{what} lacks DOF channel {d!r} (has {list(rec.names)})")
        ui, uo = inp.channel(d).unit, out.channel(d).unit
        if ui and uo and ui != uo:
            raise SignalError(f"DOF {d!r}: input unit {ui!r} differs from output unit {uo!r}")
    if resolution <= 0:
        raise SignalError(f"resolution must be > 0 Hz, got {resolution}")
    fs = inp.sample_rate
    n = inp.n_samples
    seg = 1 << max(int(np.ceil(np.log2(fs / resolution))), 4)
    seg = min(seg, 1 << int(np.floor(np.log2(n / 4))))
    x = np.column_stack([inp.column(d) for d in dofs])
    y = np.column_stack([out.column(d) for d in dofs])
    kw = {"fs": fs, "window": "hann", "nperseg": seg, "noverlap": seg // 2, "axis": 0,
          "detrend": "constant"}
    f, pxx = signal.welch(x, **kw)
    _, pyy = signal.welch(y, **kw)
    _, pxy = signal.csd(x, y, **kw)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(pxx > 0, pxy / np.where(pxx > 0, pxx, 1.0), 0.0)
        coh = np.where((pxx > 0) & (pyy > 0),
                       np.abs(pxy) ** 2 / np.where(pxx * pyy > 0, pxx * pyy, 1.0), 0.0)
    keep = (f >= band[0]) & (f <= band[1])
    averages = 1 + (n - seg) // (seg - seg // 2)
    return Transmissibility(f[keep], tuple(dofs), h[keep].astype(np.complex128),
                            np.clip(coh[keep], 0.0, 1.0), seg, averages)


def peak(
    frequency: NDArray[np.float64], magnitude: NDArray[np.float64],
    band: tuple[float, float] = (0.7, 10.0), *, crown: float = 0.95,
) -> Peak:
    """Largest ``magnitude`` in ``band`` Hz, refined by a parabola through its crown.

    The crown is the run of lines around the largest one whose magnitude is at least
    ``crown`` times it (at least the three lines around the maximum); a least-squares
    cubic in log frequency through them (a parabola when the crown has fewer than six
    lines) gives the peak: its largest local maximum inside the crown. Using the whole
    crown rather than three lines keeps the estimate steady on the broad, slightly noisy
    peak of a well-damped suspension, and the cubic follows its skew. At a band edge, or
    without a local maximum, the line itself is returned.

    Raises:
        SignalError: fewer than three frequency lines in ``band``.
    """
    f = np.asarray(frequency, dtype=np.float64)
    a = np.asarray(magnitude, dtype=np.float64)
    idx = np.flatnonzero((f >= band[0]) & (f <= band[1]) & (f > 0))
    if idx.size < 3:
        raise SignalError(f"fewer than three frequency lines in {band[0]}-{band[1]} Hz")
    i = int(idx[np.argmax(a[idx])])
    if i in (idx[0], idx[-1]):
        return Peak(float(f[i]), float(a[i]))
    lo, hi = i - 1, i + 1
    while lo - 1 >= idx[0] and a[lo - 1] >= crown * a[i]:
        lo -= 1
    while hi + 1 <= idx[-1] and a[hi + 1] >= crown * a[i]:
        hi += 1
    u = np.log(f[lo:hi + 1] / f[i])
    v = a[lo:hi + 1]
    # a cubic follows the skew of a broad, well-damped peak; a parabola needs symmetry
    deg = 3 if u.size >= 6 else 2
    poly = np.polynomial.Polynomial.fit(u, v, deg).convert()
    cands = [float(r.real) for r in np.asarray(poly.deriv().roots(), dtype=np.complex128)
             if abs(r.imag) < 1e-12 and u[0] <= r.real <= u[-1] and float(poly.deriv(2)(r.real)) < 0]
    if not cands:
        return Peak(float(f[i]), float(a[i]))
    du = max(cands, key=lambda x: float(poly(x)))
    return Peak(float(f[i] * np.exp(du)), float(poly(du)))
