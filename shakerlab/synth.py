"""Synthetic field targets: six-DOF accelerations at the base of a combine-harvester cab.

The thesis (Deprez 2009, ch. 3.2) measured the base of the cab suspension of a New
Holland CX820 under the eighteen conditions of its Table 3.1 and published the comfort
values of five of them (Table 3.2) and of a harvesting condition replicated on the
shaker (Table 7.2). The recordings are not public; this module synthesises
representative records from a physical source model of what the thesis saw in their
spectra (:mod:`shakerlab.synth_sources`: tyre modes, lug and machine lines, a broadband
floor, shocks and rough patches, shared by the DOFs through fixed participation factors).

**Length.** The thesis measured each condition "during several minutes" (ch. 3.2.2)
and gives the VDV over 5 minutes. A record of any length from a minute to ten holds
the same comfort values, because every source is bounded and the record holds the
condition's populations rather than a chance draw of them:

* the random sources are multisines of exact spectrum whose envelope is limited to
  RANDOM_PEAK x their RMS (:func:`_bounded_multisine`): a Gaussian record's peak would
  grow as sqrt(2 ln(f T)) with the length T, theirs stays at the limit;
* the lines' amplitudes fluctuate within bounds, with their harmonics in a fixed phase;
* the rough patches cover exactly the condition's fraction of the track;
* the bumps arrive at the condition's rate per unit time, at stratified places, with
  severities at the quantiles of a bounded population (:func:`~shakerlab.synth_sources.shock_severities`:
  Rayleigh, saturating where the tyre bottoms out, on the worst SHOCK_SATURATION of
  them), so that a longer record holds more bumps of the same population; the worst
  bump of every record is one on which the tyre bottoms out;
* each DOF's weighted record reaches the condition's ``peak`` x its RMS and stays
  within it (:func:`_peak_limited`: the record's amplitude spectrum is kept exactly,
  the phases are adjusted where the peaks are). The sum of a few bounded sources still
  reaches higher the longer the record, as its bumps and its tyre-mode motion meet at
  more phases; a several-minute recording's largest excursion is the condition's worst
  bump at the motion's crest, and the peak gives every record of a minute or more that
  maximum rather than one set by how its few bumps happen to meet the motion (higher
  in a long record, lower in a short one). The crest factor is thus a calibrated
  property of the condition, like its RMS;
* the independent sources' chance cross terms are removed from each DOF's level.

Five path gains, two patch contrasts and the peak per DOF and condition
(:data:`shakerlab.synth_conditions.CALIBRATION`) were calibrated offline by
``tools/calibrate_synth.py`` on five records (the default one, three of 60 s and one of
300 s, with other seeds), so that the weighted RMS, 5-minute VDV (``VDV_T (300 s /
T)^(1/4)``, the fourth-root time rule by which the thesis adjusts its VDVs to five
minutes, ch. 7.2) and crest factor of every DOF match the thesis; the tests check them
on seeds and lengths the calibration did not see.

The record is band-limited to 0.3-40 Hz (the thesis low-passed its recordings at 40 Hz
and removed the mean), and faded in and out over one second so that a weighting filter
or a shaker starting from rest sees no step. The sources are generated on a grid of
about 200 Hz (the thesis' recording rate) and the band-limited record is interpolated
exactly to the requested rate.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import SignalError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.synth_conditions import CALIBRATION, Condition, DofLevels
from shakerlab.synth_sources import (
    DEFAULT_DURATION,
    DEFAULT_RATE,
    DEFAULT_SEED,
    DOF_WEIGHTINGS,
    FADE,
    SourceSet,
    _band_gain,
    _freqs,
    _grid,
    _power_ms,
    condition,
    patch_envelope,
    physical_sources,
)

if TYPE_CHECKING:
    from shakerlab.signals import TimeHistory

FloatArray = NDArray[np.float64]

__all__ = [
    "BUNDLED_CONDITIONS",
    "DEFAULT_DURATION",
    "DEFAULT_RATE",
    "DEFAULT_SEED",
    "DOF_NAMES",
    "DOF_UNITS",
    "DOF_WEIGHTINGS",
    "assemble",
    "assemble_dof",
    "band_limit",
    "bundled_target",
    "combine",
    "condition",
    "levels_for",
    "modulate",
    "synthesize",
]
DOF_UNITS: tuple[str, ...] = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")


#: the conditions shipped as package data (``shakerlab/data/targets/<numeral>.rsp``)
BUNDLED_CONDITIONS: tuple[str, ...] = ("IX", "XIV", "XVIII")


# the weighted record's peak limit: phase iterations at most, and the excess tolerated
PEAK_ITERATIONS = 30
PEAK_TOLERANCE = 0.01
PEAK_RAISE_WIDTH = 0.4  # s, the stretch around a short record's largest excursion raised
PEAK_MARGIN = 2.0 * FADE  # s, from either end of the record, where no excursion is raised


def _fade(n: int, fs: float) -> FloatArray | None:
    """Raised-cosine fade-in and fade-out window of FADE s, ``(n,)`` (None if too short)."""
    m = int(round(FADE * fs))
    if not 0 < 2 * m <= n:
        return None
    window = np.ones(n)
    window[:m] = np.sin(0.5 * np.pi * np.arange(m) / m) ** 2
    window[n - m:] = window[:m][::-1]
    return window


def _faded(y: FloatArray, fs: float) -> FloatArray:
    """``y`` (last axis time) faded in and out, zero mean, starting and ending at zero."""
    window = _fade(y.shape[-1], fs)
    if window is None:
        return y
    y = y * window
    # the fades leave a small mean; remove it with the window's shape so that the
    # record still starts and ends at exactly zero
    return y - (np.mean(y, axis=-1, keepdims=True) / np.mean(window)) * window


def band_limit(x: FloatArray, fs: float) -> FloatArray:
    """Zero-phase band limit to BAND_LOW-BAND_HIGH Hz, fade in/out, zero mean; last axis."""
    n = x.shape[-1]
    gain = _band_gain(_freqs(n, fs))
    return _faded(np.fft.irfft(np.fft.rfft(x, axis=-1) * gain, n, axis=-1), fs)


def modulate(x: FloatArray, patches: FloatArray, contrast: float) -> FloatArray:
    """``x`` modulated by :func:`patch_envelope`, at ``x``'s mean square.

    The envelope has unit mean square, so this is the modulated record's expected mean
    square; fixing it removes the chance correlation of a few patches with the local
    power of a narrow-band source (a tyre mode), which would otherwise move the level
    from one seed to the next.
    """
    if contrast == 0.0:
        return x
    y = patch_envelope(patches, contrast) * x
    ms, ms_y = float(np.mean(x * x)), float(np.mean(y * y))
    return y * np.sqrt(ms / ms_y) if ms_y > 0.0 else y


def combine(
    groups: dict[str, FloatArray],
    patches: FloatArray,
    levels: DofLevels,
    fs: float,
    dof: str,
    *,
    n_output: int | None = None,
) -> FloatArray:
    """One DOF's record from its source groups (``principal``, ``lines``, ``random``,
    ``floor``, ``shocks``, each ``(n,)`` at ``fs`` Hz) and its calibrated levels.

    The contributions are band-limited and their sum is scaled to the sum of their
    comfort-weighted mean squares (``dof``'s weighting): the independent sources' cross
    terms, which are zero in expectation but not in one record, do not move the
    record's level. With a ``levels.peak`` the weighted record is held within ``peak`` x
    that RMS (:func:`_peak_limited`). The record is then interpolated exactly
    (zero-padded spectrum) to ``n_output`` samples over the same duration (default
    ``n``), faded in and out.

    Returns:
        ``(n_output,)`` in m/s^2 or rad/s^2.
    """
    from scipy import fft

    n = patches.size
    terms = [
        modulate(levels.principal * groups["principal"] + levels.lines * groups["lines"],
                 patches, levels.line_contrast),
        levels.random * modulate(groups["random"], patches, levels.random_contrast),
        levels.floor * groups["floor"],
        levels.shocks * groups["shocks"],
    ]
    _f, gain, weighting = _grid(dof, n, fs)
    w2 = np.abs(weighting) ** 2 * gain * gain
    total = np.zeros(gain.size, dtype=np.complex128)
    expected = 0.0
    for term in terms:
        if np.any(term):
            spectrum = fft.rfft(term)
            expected += _power_ms(np.abs(spectrum) ** 2 * w2, n)
            total += spectrum
    actual = _power_ms(np.abs(total) ** 2 * w2, n)
    total *= gain * (np.sqrt(expected / actual) if actual > 0.0 else 1.0)
    if levels.peak > 0.0 and expected > 0.0:
        total = _peak_limited(total, weighting, n, levels.peak * np.sqrt(expected), fs=fs)
    k = n if n_output is None else int(n_output)
    y = np.asarray(fft.irfft(total * (k / n), k), dtype=np.float64)
    return _faded(y, fs * k / n)


def _peak_limited(
    spectrum: NDArray[np.complex128],
    weighting: NDArray[np.complex128],
    n: int,
    limit: float,
    *,
    fs: float,
) -> NDArray[np.complex128]:
    """The rfft of an ``n``-sample record (``fs`` Hz) whose weighted version reaches
    ``limit`` and stays within it.

    The record seen through ``weighting`` (complex response on the bins) is clipped at
    +-``limit``, or, when its largest excursion falls short of the limit (a record whose
    worst bump did not happen to meet the motion's crest), that excursion is raised to
    it over PEAK_RAISE_WIDTH s (a Hann-shaped local gain; the largest excursion at least
    PEAK_MARGIN s from either end); then its amplitude spectrum is restored, keeping the
    new phases, until that excursion is within PEAK_TOLERANCE of the limit and none
    exceeds it by more (at most PEAK_ITERATIONS times). The amplitude spectrum,
    so the PSD, the RMS and the lines, stays exactly the record's; only the phases move,
    where the peaks are.
    """
    from scipy import fft

    magnitude = np.abs(spectrum * weighting)
    keep = magnitude > 0.0
    weighted = spectrum * weighting
    half = max(1, int(round(0.5 * PEAK_RAISE_WIDTH * fs)))
    bell = np.hanning(2 * half + 1)
    # the excursion raised lies clear of the fades (and of the start of a weighting
    # filter run from rest, for which the record is not periodic)
    margin = min(int(round(PEAK_MARGIN * fs)), max(0, n // 2 - half - 1))
    for _ in range(PEAK_ITERATIONS):
        x = fft.irfft(weighted, n)
        peak = float(np.max(np.abs(x)))
        k = margin + int(np.argmax(np.abs(x[margin:n - margin])))
        inner = float(abs(x[k]))
        if (abs(inner / limit - 1.0) <= PEAK_TOLERANCE
                and peak <= limit * (1.0 + PEAK_TOLERANCE)) or peak == 0.0:
            break
        if peak > limit * (1.0 + PEAK_TOLERANCE):
            x = np.clip(x, -limit, limit)
        else:
            lo, hi = max(0, k - half), min(n, k + half + 1)
            x[lo:hi] *= 1.0 + (limit / inner - 1.0) * bell[lo - k + half:hi - k + half]
        new = fft.rfft(x)
        modulus = np.abs(new)
        weighted = np.where(keep & (modulus > 0.0),
                            magnitude * new / np.where(modulus > 0.0, modulus, 1.0), 0.0)
    out = np.where(keep, weighted / np.where(keep, weighting, 1.0), 0.0)
    return np.asarray(out, dtype=np.complex128)


def assemble_dof(sources: SourceSet, dof: int, levels: DofLevels) -> FloatArray:
    """One DOF's record, ``(n_output,)``, from the sources and that DOF's calibrated levels."""
    groups = {g: getattr(sources, g)[dof] for g in ("principal", "lines", "random", "floor",
                                                     "shocks")}
    return combine(groups, sources.patches, levels, sources.sample_rate, DOF_NAMES[dof],
                   n_output=sources.n_output)


def assemble(sources: SourceSet, levels: tuple[DofLevels, ...]) -> FloatArray:
    """The six-DOF record, ``(n_output, 6)`` in m/s^2 and rad/s^2, at the output rate."""
    if len(levels) != 6:
        raise SignalError(f"need levels for 6 DOFs, got {len(levels)}")
    return np.column_stack([assemble_dof(sources, d, lv) for d, lv in enumerate(levels)])


def levels_for(cond: Condition | str) -> tuple[DofLevels, ...]:
    """The calibrated DOF levels ``cond`` uses (its own, or its parent's)."""
    c = condition(cond) if isinstance(cond, str) else cond
    if c.parent not in CALIBRATION:
        raise SignalError(
            f"condition {c.numeral}: no calibrated levels for its parent {c.parent} "
            "(run tools/calibrate_synth.py)"
        )
    return CALIBRATION[c.parent]


def synthesize(
    cond: Condition | str,
    *,
    duration: float = DEFAULT_DURATION,
    sample_rate: float = DEFAULT_RATE,
    seed: int = DEFAULT_SEED,
) -> TimeHistory:
    """Six-DOF cab-base accelerations of thesis Table 3.1 condition ``cond``.

    Args:
        cond: a :class:`Condition` or its numeral (``"IX"``).
        duration: record length, s, at least 10 (default 81.92 s = 65536 samples at
            800 Hz); the calibrated comfort values hold for any length from 60 s to
            600 s (the 5-minute VDV by the fourth-root time rule).
        sample_rate: Hz, at least 100 (default 800, the rig's rate).
        seed: seed of the random sources; the calibrated values hold for any seed.

    Returns:
        A :class:`~shakerlab.signals.TimeHistory` with channels ``x y z roll pitch
        yaw`` (m/s^2, rad/s^2), metadata naming the condition, seed and whether the
        condition is calibrated.

    Raises:
        SignalError: unknown condition, rate below 100 Hz, duration below 10 s.
    """
    from shakerlab.signals import Channel, TimeHistory

    c = condition(cond) if isinstance(cond, str) else cond
    levels = levels_for(c)
    data = assemble(physical_sources(c, sample_rate=sample_rate, duration=duration, seed=seed), levels)
    descriptions = {
        "x": "longitudinal acceleration at the cab base",
        "y": "lateral acceleration at the cab base",
        "z": "vertical acceleration at the cab base",
        "roll": "angular acceleration about x at the cab base",
        "pitch": "angular acceleration about y at the cab base",
        "yaw": "angular acceleration about z at the cab base",
    }
    channels = [Channel(n, u, descriptions[n]) for n, u in zip(DOF_NAMES, DOF_UNITS, strict=True)]
    metadata = {
        "source": "shakerlab.synth",
        "condition": c.numeral,
        "description": c.description,
        "seed": str(int(seed)),
        "calibrated": "yes" if c.calibrated else f"no (uses the path gains of {c.parent})",
    }
    return TimeHistory(data, float(sample_rate), channels, metadata=metadata)


def bundled_target(cond: str) -> Path:
    """Path of the bundled target file of condition ``cond`` (``"IX"``, ``"XIV"``, ``"XVIII"``).

    The files are RPC III FLOATING_POINT records of :func:`synthesize` with the default
    seed, rate and duration, in DOF channels; regenerate them with
    ``python tools/calibrate_synth.py --write-bundled``.

    Raises:
        SignalError: a condition that is not bundled.
        FileNotFoundError: the package data is missing (a broken install).
    """
    key = cond.strip().upper()
    if key not in BUNDLED_CONDITIONS:
        raise SignalError(
            f"no bundled target for condition {cond!r}; bundled: {', '.join(BUNDLED_CONDITIONS)}"
        )
    ref = resources.files("shakerlab.data").joinpath("targets", f"{key}.rsp")
    path = Path(str(ref))
    if not path.is_file():
        raise FileNotFoundError(f"bundled target {path} is missing; reinstall shakerlab")
    return path
